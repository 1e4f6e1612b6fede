# One image for every role of a swarm deployment: router, coordinator, env, agents.
#   docker build -f deploy/Dockerfile -t consensus-swarm .      (from the repository root)
#   docker run --rm consensus-swarm --help
# The entrypoint is `swarm`: the container's command is a subcommand and its flags
# (router, run, env, agent, secret, status; see deploy/docker-compose.yml).
FROM python:3.11-slim

ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1

# The CPU build of torch first, from PyTorch's own index: `pip install .` then finds
# torch==2.13.0 satisfied instead of pulling the multi-GB CUDA build from PyPI.
RUN pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu

WORKDIR /src
COPY pyproject.toml README.md deploy/constraints.txt ./
COPY agent ./agent
COPY environment ./environment
COPY processes ./processes
COPY coordinator ./coordinator
COPY topologies ./topologies
COPY protocol ./protocol
COPY experiments ./experiments
COPY config ./config
COPY runtime ./runtime
COPY swarm ./swarm
COPY webview ./webview
COPY consensus_swarm ./consensus_swarm
# Every dependency at the version the tests passed with (deploy/constraints.txt), not the newest.
RUN pip install -c constraints.txt . && rm -rf /src

# An unprivileged user; /etc/swarm is the working directory, against which the relative
# certificate and dictionary paths of deploy/zenoh/*.json5 resolve (mount certs/ and the
# configs there); /var/lib/swarm holds run directories and agents' state (mount volumes).
RUN useradd --system --uid 10001 --user-group --home-dir /var/lib/swarm --no-create-home swarm \
    && mkdir -p /etc/swarm /var/lib/swarm/runs /var/lib/swarm/state \
    && chown -R swarm:swarm /var/lib/swarm
ENV HOME=/var/lib/swarm \
    MPLCONFIGDIR=/tmp/matplotlib
WORKDIR /etc/swarm
USER 10001:10001
EXPOSE 7447

ENTRYPOINT ["swarm"]
CMD ["--help"]
