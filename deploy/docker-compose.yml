# A whole swarm run on one Docker host: a Zenoh router (mutual TLS + user/password), the
# environment, agents 0..4 and the coordinator, each in its own container; every message is
# also authenticated: the coordinator alone holds the run's master secret, every other container
# the credentials of its own role only. From the repository root:
#
#   deploy/certs/make-certs.sh deploy/site/certs router localhost
#   cp deploy/zenoh/users.txt deploy/zenoh/client-tls.json5 deploy/site/
#   pw=$(openssl rand -hex 24)
#   sed -i "s/CHANGE-ME-swarm-password/$pw/" deploy/site/users.txt deploy/site/client-tls.json5
#   sed -i "/^operator:/d" deploy/site/users.txt
#   swarm secret deploy/site/run.secret
#   mkdir -p deploy/site/credentials
#   for role in env agent/0 agent/1 agent/2 agent/3 agent/4; do
#     swarm credentials issue --secret-file deploy/site/run.secret --run demo --agents 5 \
#       --role $role -o deploy/site/credentials/$(echo $role | tr / -).cred
#   done
#   sudo chown -R 10001:10001 deploy/site     # the containers run as uid 10001 (see Dockerfile)
#   docker compose -f deploy/docker-compose.yml up --build
#   docker compose -f deploy/docker-compose.yml exec coordinator swarm status --run /var/lib/swarm/runs/demo
#
# The router certificate must name "router" (the service's DNS name), as above. A new run:
# a new secret, its credentials issued with --run second, and RUN_ID=second docker compose ... up. The run directory is
# in the `runs` volume. Agents on other hosts: publish the router's port (ports: below), make
# the router certificate for the host's address too, and start them as in deploy/README.md.
name: consensus-swarm

x-swarm: &swarm
  image: consensus-swarm:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  init: true
  read_only: true
  tmpfs:
    - /tmp
  cap_drop:
    - ALL
  security_opt:
    - no-new-privileges:true
  working_dir: /etc/swarm
  stop_grace_period: 30s

services:
  router:
    <<: *swarm
    command: [router, --listen, tls/0.0.0.0:7447, --zenoh-config, /etc/swarm/zenoh/router-tls.json5]
    volumes:
      - ./zenoh/router-tls.json5:/etc/swarm/zenoh/router-tls.json5:ro
      - ./site/users.txt:/etc/swarm/users.txt:ro
      - ./site/certs/ca.pem:/etc/swarm/certs/ca.pem:ro
      - ./site/certs/router.pem:/etc/swarm/certs/router.pem:ro
      - ./site/certs/router-key.pem:/etc/swarm/certs/router-key.pem:ro
    restart: unless-stopped
    # ports:
    #   - "7447:7447"

  env:
    <<: *swarm
    command: [env, --connect, tls/router:7447, --run, "${RUN_ID:-demo}",
              --credentials, /run/secrets/credentials, --zenoh-config, /run/secrets/client-tls.json5,
              --state-dir, "/var/lib/swarm/state/${RUN_ID:-demo}/env", --join-timeout, "600"]
    volumes: &client-volumes
      - ./site/certs/ca.pem:/etc/swarm/certs/ca.pem:ro
      - ./site/certs/client.pem:/etc/swarm/certs/client.pem:ro
      - ./site/certs/client-key.pem:/etc/swarm/certs/client-key.pem:ro
      - state:/var/lib/swarm/state
    secrets:
      - &zenoh-client {source: zenoh_client, target: client-tls.json5}
      - {source: env_credentials, target: credentials}
    depends_on: [router]
    restart: on-failure

  agent-0:
    <<: *swarm
    command: [agent, --id, "0", --connect, tls/router:7447, --run, "${RUN_ID:-demo}",
              --credentials, /run/secrets/credentials, --zenoh-config, /run/secrets/client-tls.json5,
              --state-dir, "/var/lib/swarm/state/${RUN_ID:-demo}/agent-0", --join-timeout, "600"]
    volumes: *client-volumes
    secrets: [*zenoh-client, {source: agent_0_credentials, target: credentials}]
    depends_on: [router]
    restart: on-failure

  agent-1:
    <<: *swarm
    command: [agent, --id, "1", --connect, tls/router:7447, --run, "${RUN_ID:-demo}",
              --credentials, /run/secrets/credentials, --zenoh-config, /run/secrets/client-tls.json5,
              --state-dir, "/var/lib/swarm/state/${RUN_ID:-demo}/agent-1", --join-timeout, "600"]
    volumes: *client-volumes
    secrets: [*zenoh-client, {source: agent_1_credentials, target: credentials}]
    depends_on: [router]
    restart: on-failure

  agent-2:
    <<: *swarm
    command: [agent, --id, "2", --connect, tls/router:7447, --run, "${RUN_ID:-demo}",
              --credentials, /run/secrets/credentials, --zenoh-config, /run/secrets/client-tls.json5,
              --state-dir, "/var/lib/swarm/state/${RUN_ID:-demo}/agent-2", --join-timeout, "600"]
    volumes: *client-volumes
    secrets: [*zenoh-client, {source: agent_2_credentials, target: credentials}]
    depends_on: [router]
    restart: on-failure

  agent-3:
    <<: *swarm
    command: [agent, --id, "3", --connect, tls/router:7447, --run, "${RUN_ID:-demo}",
              --credentials, /run/secrets/credentials, --zenoh-config, /run/secrets/client-tls.json5,
              --state-dir, "/var/lib/swarm/state/${RUN_ID:-demo}/agent-3", --join-timeout, "600"]
    volumes: *client-volumes
    secrets: [*zenoh-client, {source: agent_3_credentials, target: credentials}]
    depends_on: [router]
    restart: on-failure

  agent-4:
    <<: *swarm
    command: [agent, --id, "4", --connect, tls/router:7447, --run, "${RUN_ID:-demo}",
              --credentials, /run/secrets/credentials, --zenoh-config, /run/secrets/client-tls.json5,
              --state-dir, "/var/lib/swarm/state/${RUN_ID:-demo}/agent-4", --join-timeout, "600"]
    volumes: *client-volumes
    secrets: [*zenoh-client, {source: agent_4_credentials, target: credentials}]
    depends_on: [router]
    restart: on-failure

  coordinator:
    <<: *swarm
    # --spawn none: the env and the agents are the services above; it waits for them to join.
    command: [run, --agents, "5", --episodes, "200", --connect, tls/router:7447, --spawn, none,
              --run-id, "${RUN_ID:-demo}", --secret-file, /run/secrets/run_secret,
              --zenoh-config, /run/secrets/client-tls.json5, --join-timeout, "600",
              --out, "/var/lib/swarm/runs/${RUN_ID:-demo}", --no-progress]
    volumes:
      - ./site/certs/ca.pem:/etc/swarm/certs/ca.pem:ro
      - ./site/certs/client.pem:/etc/swarm/certs/client.pem:ro
      - ./site/certs/client-key.pem:/etc/swarm/certs/client-key.pem:ro
      - runs:/var/lib/swarm/runs
    secrets: [*zenoh-client, run_secret]  # the master secret: the coordinator's alone
    depends_on: [router]
    restart: "no"

secrets:
  run_secret:
    file: ./site/run.secret
  env_credentials:
    file: ./site/credentials/env.cred
  agent_0_credentials:
    file: ./site/credentials/agent-0.cred
  agent_1_credentials:
    file: ./site/credentials/agent-1.cred
  agent_2_credentials:
    file: ./site/credentials/agent-2.cred
  agent_3_credentials:
    file: ./site/credentials/agent-3.cred
  agent_4_credentials:
    file: ./site/credentials/agent-4.cred
  zenoh_client:
    file: ./site/client-tls.json5

volumes:
  runs:
  state:
