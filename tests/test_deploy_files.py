"""deploy/: the Zenoh configs load, the YAML and systemd units parse and use only the `swarm` CLI that
exists (subcommands and flags), and make-certs.sh makes certificates that openssl verifies."""

from __future__ import annotations

import configparser
import json
import os
import re
import shlex
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
import typer.main
import yaml
import zenoh

from consensus_swarm.swarm.cli import app

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
ZENOH_DIR = DEPLOY / "zenoh"
MAKE_CERTS = DEPLOY / "certs" / "make-certs.sh"
JSON5 = sorted(ZENOH_DIR.glob("*.json5"))
UNITS = sorted((DEPLOY / "systemd").glob("*.service"))
PLACEHOLDER = "CHANGE-ME-swarm-password"
# The subcommands a deployment may use, and the site-directory files the configs may name.
SUBCOMMANDS = {"router", "secret", "credentials issue", "credentials acl", "run", "agent", "env", "status"}
CERT_FILES = {"ca.pem", "router.pem", "router-key.pem", "client.pem", "client-key.pem"}
SITE_FILES = {f"certs/{name}" for name in CERT_FILES} | {"users.txt"}


def _cli() -> dict[str, tuple[set[str], set[str]]]:
    """{subcommand: (every option spelling, the options it requires)} of the real `swarm` CLI."""
    group = typer.main.get_command(app)
    out = {}
    commands = [(name, cmd) for name, cmd in group.commands.items() if not hasattr(cmd, "commands")]
    commands += [(f"{name} {sub}", c) for name, cmd in group.commands.items() for sub, c in getattr(cmd, "commands", {}).items()]
    for name, cmd in commands:
        opts = {o for p in cmd.params for o in (*p.opts, *getattr(p, "secondary_opts", ())) if o.startswith("-")}
        required = {p.opts[0] for p in cmd.params if p.required and p.opts[0].startswith("-")}
        out[name] = (opts, required)
    for param in group.params:  # (the root's own options, `swarm --version`: a command of no flags)
        out.update({o: (set(), set()) for o in param.opts if o.startswith("--")})
    return out


CLI = _cli()


def check_swarm_command(argv: list[str], where: str, allowed: set[str] | None = SUBCOMMANDS) -> dict[str, str]:
    """``argv`` = [subcommand, args...] of `swarm`: a subcommand (of ``allowed``, None: any), its real
    flags, its required ones; returns {flag: value} (flags followed by a value)."""
    assert argv, where
    if argv[0] in ("topology", "credentials") and len(argv) > 1:
        argv = [f"{argv[0]} {argv[1]}", *argv[2:]]
    sub = argv[0]
    assert allowed is None or sub in allowed, f"{where}: `swarm {sub}` is not a subcommand a deployment uses"
    assert sub in CLI, f"{where}: the CLI has no `swarm {sub}`"
    opts, required = CLI[sub]
    values: dict[str, str] = {}
    for i, tok in enumerate(argv[1:], 1):
        if tok.startswith("--") or (len(tok) == 2 and tok[0] == "-" and tok[1].isalpha()):
            flag = tok.split("=", 1)[0]
            assert flag in opts, f"{where}: `swarm {sub}` has no option {flag}"
            nxt = argv[i + 1] if i + 1 < len(argv) else ""
            values[flag] = tok.split("=", 1)[1] if "=" in tok else ("" if nxt.startswith("--") else nxt)
    missing = required - set(values)
    assert not missing, f"{where}: `swarm {sub}` needs {sorted(missing)}"
    if sub == "run" and "--spawn" in values:
        assert values["--spawn"] in {"all", "env", "none", "${SPAWN}"}, f"{where}: --spawn {values['--spawn']}"
    return values


def shell_commands(line: str):
    """The simple commands of a shell line (split at ``&&``, ``;``, ``|``, ``&``, redirections), as word lists."""
    lex = shlex.shlex(line, posix=True, punctuation_chars=True)
    lex.whitespace_split = True
    cmd: list[str] = []
    for tok in lex:
        if tok and set(tok) <= set("&|;<>()"):
            if cmd:
                yield cmd
            cmd = []
        else:
            cmd.append(tok)
    if cmd:
        yield cmd


def swarm_argv(words: list[str]) -> list[str] | None:
    """The `swarm ...` command in a shell command's words (executable named swarm), or None."""
    for i, w in enumerate(words):
        if w == "swarm" or w.endswith("/swarm"):
            return words[i + 1:]
    return None


def users() -> dict[str, str]:
    lines = (ZENOH_DIR / "users.txt").read_text().splitlines()
    return dict(line.split(":", 1) for line in lines)


def make_certs(out: Path, *names: str, clients: str | None = None) -> subprocess.CompletedProcess:
    env = {"PATH": "/usr/bin:/bin"}
    if clients is not None:
        env["CLIENTS"] = clients
    return subprocess.run(
        ["bash", str(MAKE_CERTS), str(out), *names], check=False, capture_output=True, text=True, timeout=60, env=env
    )


# ------------------------------------------------------------------ Zenoh configs
def test_the_expected_configs_exist():
    names = {p.name for p in JSON5}
    assert {"router.json5", "router-tls.json5", "router-tls-acl.json5", "client.json5", "client-tls.json5",
            "peer.json5", "zenohd.json5"} <= names


@pytest.mark.parametrize("path", JSON5, ids=lambda p: p.name)
def test_zenoh_config_loads(path, tmp_path, monkeypatch):
    """zenoh.Config.from_file accepts the file (it refuses unknown keys and values), from a directory
    where none of the referenced files exist: loading does not check them, opening a session does."""
    monkeypatch.chdir(tmp_path)
    cfg = zenoh.Config.from_file(str(path))
    mode = json.loads(cfg.get_json("mode"))
    assert mode in {"router", "client", "peer"}
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    tls = json.loads(cfg.get_json("transport/link/tls"))
    usrpwd = json.loads(cfg.get_json("transport/auth/usrpwd"))
    named = [v for k, v in tls.items() if isinstance(v, str) and not k.endswith("_base64")]
    named += [usrpwd["dictionary_file"]] if usrpwd.get("dictionary_file") else []
    for p in named:
        assert not os.path.isabs(p) and p in SITE_FILES, f"{path.name}: {p} is not a site-directory file"
    if mode in {"router", "peer"}:
        assert usrpwd["dictionary_file"] == "users.txt", f"{path.name}: a listener must demand user/password"
    if path.name.endswith("-roles.json5"):  # every process logs in as its own role (protocol.acl)
        assert not usrpwd.get("user") and not usrpwd.get("password"), f"{path.name}: names a user of its own"
    elif mode in {"client", "peer"}:
        assert usrpwd["user"] in users() and usrpwd["password"] == PLACEHOLDER == users()[usrpwd["user"]]
    if "tls" in path.name or path.name in {"zenohd.json5", "peer.json5"}:
        assert tls["enable_mtls"] is True and tls["root_ca_certificate"] == "certs/ca.pem"
        assert json.loads(cfg.get_json("transport/link/protocols")) == ["tls"], f"{path.name}: TLS only"
        if mode == "router":
            assert tls["listen_certificate"] == "certs/router.pem" and tls["listen_private_key"] == "certs/router-key.pem"
        else:
            assert tls["connect_certificate"] == "certs/client.pem" and tls["connect_private_key"] == "certs/client-key.pem"


def test_zenohd_config_is_router_tls_for_zenohd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ours, theirs = (zenoh.Config.from_file(str(ZENOH_DIR / n)) for n in ("router-tls.json5", "zenohd.json5"))
    for key in ("mode", "transport/link/tls", "transport/link/protocols", "transport/auth", "scouting/multicast/enabled"):
        assert json.loads(ours.get_json(key)) == json.loads(theirs.get_json(key)), key
    # zenohd has nobody to set these for it: the values `swarm router` sets
    assert json.loads(theirs.get_json("listen/endpoints")) == ["tls/0.0.0.0:7447"]
    assert json.loads(theirs.get_json("transport/shared_memory/enabled")) is False


def test_access_control_config(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    acl = json.loads(zenoh.Config.from_file(str(ZENOH_DIR / "router-tls-acl.json5")).get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert acl["policies"]
    for policy in acl["policies"]:
        for rule in policy["rules"]:
            assert rules[rule]["permission"] == "allow"
            assert all(k.startswith("swarm/") for k in rules[rule]["key_exprs"]), rules[rule]["key_exprs"]
        for subject in policy["subjects"]:
            assert subjects[subject]["usernames"], "a subject of the swarm's users"
            assert set(subjects[subject]["usernames"]) <= set(users())
    allowed = {m for r in rules.values() for m in r["messages"]}
    assert allowed == {"put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                       "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"}


def test_users_dictionary_has_only_user_password_lines():
    """Zenoh reads every line as user:password (a '#' comment with a ':' would be a user), none blank."""
    lines = (ZENOH_DIR / "users.txt").read_text().splitlines()
    assert lines and all(re.fullmatch(r"[A-Za-z0-9_.-]+:CHANGE-ME-[A-Za-z0-9-]+", line) for line in lines), lines
    assert "swarm" in users()


# ------------------------------------------------------------------ certificates
def test_make_certs(tmp_path):
    out = tmp_path / "certs"
    r = make_certs(out, "10.0.0.1", "router.example", "127.0.0.1")
    assert r.returncode == 0, r.stderr
    assert {p.name for p in out.iterdir()} == CERT_FILES | {"ca-key.pem"}
    for key in out.glob("*-key.pem"):
        assert stat.S_IMODE(key.stat().st_mode) == 0o600, key
    ca = str(out / "ca.pem")
    for cert, purpose in (("router.pem", "sslserver"), ("router.pem", "sslclient"), ("client.pem", "sslclient")):
        v = subprocess.run(["openssl", "verify", "-purpose", purpose, "-CAfile", ca, str(out / cert)], check=False,
                           capture_output=True, text=True, timeout=30)
        assert v.returncode == 0 and v.stdout.strip().endswith("OK"), (cert, purpose, v.stdout, v.stderr)
    san = subprocess.run(["openssl", "x509", "-in", str(out / "router.pem"), "-noout", "-ext", "subjectAltName"], check=False,
                         capture_output=True, text=True, timeout=30).stdout
    assert "IP Address:10.0.0.1" in san and "DNS:router.example" in san and "IP Address:127.0.0.1" in san, san
    # a rerun keeps the CA and the existing certificates, and adds client certificates
    before = (out / "ca.pem").read_bytes(), (out / "router.pem").read_bytes()
    again = make_certs(out, "10.0.0.1", clients="client host-b")
    assert again.returncode == 0, again.stderr
    assert ((out / "ca.pem").read_bytes(), (out / "router.pem").read_bytes()) == before
    v = subprocess.run(
        ["openssl", "verify", "-CAfile", ca, str(out / "host-b.pem")], check=False, capture_output=True, text=True, timeout=30
    )
    assert v.returncode == 0, v.stderr
    subject = subprocess.run(["openssl", "x509", "-in", str(out / "host-b.pem"), "-noout", "-subject"], check=False,
                             capture_output=True, text=True, timeout=30).stdout
    assert "CN = host-b" in subject or "CN=host-b" in subject, subject


def test_make_certs_usage(tmp_path):
    r = make_certs(tmp_path / "x")
    assert r.returncode == 2 and r.stderr.startswith("usage:")
    assert not (tmp_path / "x").exists()
    bad = make_certs(tmp_path / "y", "10.0.0.1", clients="../evil")
    assert bad.returncode == 2 and "bad client name" in bad.stderr


# ------------------------------------------------------------------ docker
def test_dockerfile():
    text = (DEPLOY / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.11-slim\b", text, re.MULTILINE)
    torch = re.search(r"^RUN pip install torch==2\.13\.0 --index-url https://download\.pytorch\.org/whl/cpu$", text, re.MULTILINE)
    project = re.search(r"^RUN pip install -c constraints\.txt \.(\s|$)", text, re.MULTILINE)
    assert torch and project and torch.start() < project.start(), "CPU torch first, then the project"
    assert re.search(r'^ENTRYPOINT \["swarm"\]', text, re.MULTILINE)
    # every package of the project is copied into the build
    import tomllib

    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    for package in sorted({p.split(".")[0] for p in packages}):  # (a sub-package comes with its package's folder)
        assert re.search(rf"^COPY {package} ", text, re.MULTILINE), f"Dockerfile does not copy {package}/"
    assert re.search(r"^COPY .*deploy/constraints\.txt \./$", text, re.MULTILINE)


def test_the_image_installs_pinned_dependencies():
    """deploy/constraints.txt pins every dependency the project declares (and the tensorboard and web
    extras'), each to one version."""
    import tomllib

    from packaging.requirements import Requirement

    pins = {}
    for line in (DEPLOY / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            assert version and not any(c in version for c in "<>=,*"), f"not a pin: {line!r}"
            pins[name.lower().replace("_", "-")] = version
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    for dependency in project["dependencies"] + extras["tensorboard"] + extras["web"]:
        requirement = Requirement(dependency)
        name = requirement.name.lower().replace("_", "-")
        assert name in pins, f"{name} is not pinned in deploy/constraints.txt"
        assert requirement.specifier.contains(pins[name].split("+")[0]), f"{name}=={pins[name]} breaks {dependency}"


def test_compose_file():
    compose = yaml.safe_load((DEPLOY / "docker-compose.yml").read_text())
    services = compose["services"]
    assert set(services) == {"router", "env", "coordinator", *(f"agent-{i}" for i in range(5))}
    secrets = compose["secrets"]
    for name, spec in secrets.items():
        assert spec["file"].startswith("./site/"), f"secret {name}: site material, out of the repository"
    named_volumes = set(compose.get("volumes") or {})
    ids, runs = [], set()
    for name, svc in services.items():
        argv = svc["command"]
        values = check_swarm_command(argv, f"compose service {name}")
        assert svc.get("read_only") is True and "ALL" in svc.get("cap_drop", []), name
        mounted = {}  # path in the container -> secret name
        for s in svc.get("secrets", []):
            src, target = (s, s) if isinstance(s, str) else (s["source"], s.get("target", s["source"]))
            assert src in secrets, f"{name}: undefined secret {src}"
            mounted[target if target.startswith("/") else f"/run/secrets/{target}"] = src
        for vol in svc.get("volumes", []):
            source = vol.split(":", 1)[0]
            assert source.startswith("./") or source in named_volumes, f"{name}: undefined volume {source}"
            if source.startswith("./"):
                assert (DEPLOY / source).resolve().is_relative_to(DEPLOY), source
        if argv[0] == "router":
            assert values["--listen"].startswith("tls/") and values["--zenoh-config"].endswith("router-tls.json5")
            assert not mounted, "the router needs no run secret"
            continue
        # clients: the client config and the master secret (the coordinator) or the role's own
        # credentials (everyone else) are compose secrets; no other container holds the master
        if argv[0] == "run":
            assert mounted.get(values["--secret-file"]) == "run_secret", name
        else:
            role = "env" if argv[0] == "env" else f"agent_{values['--id']}"
            assert mounted.get(values["--credentials"]) == f"{role}_credentials", name
            assert "run_secret" not in mounted.values(), name
            assert secrets[f"{role}_credentials"]["file"] == f"./site/credentials/{role.replace('_', '-')}.cred"
        assert values["--zenoh-config"] in mounted, name
        assert values["--connect"] == "tls/router:7447", name
        runs.add(values.get("--run") or values.get("--run-id"))
        if argv[0] == "agent":
            ids.append(int(values["--id"]))
            assert name == f"agent-{values['--id']}"
            assert svc.get("restart") == "on-failure"
        if argv[0] == "run":
            assert values["--spawn"] == "none" and values["--agents"] == "5"
            assert any(v.split(":")[0] == "runs" for v in svc["volumes"]), "the run directory is on a volume"
            assert values["--out"].startswith("/var/lib/swarm/runs/")
    assert sorted(ids) == [0, 1, 2, 3, 4]
    assert len(runs) == 1, runs


# ------------------------------------------------------------------ systemd
def parse_unit(path: Path) -> dict[str, dict[str, list[str]]]:
    """A unit file as {section: {key: [values]}} (keys may repeat)."""
    # configparser checks the syntax (sections, key=value) ...
    configparser.ConfigParser(strict=False, interpolation=None).read_string(path.read_text())
    # ... and this keeps repeated keys.
    sections: dict[str, dict[str, list[str]]] = {}
    current = None
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("["):
            current = sections.setdefault(line.strip("[]"), {})
            continue
        key, _, value = line.partition("=")
        assert current is not None, f"{path.name}: {line!r} outside a section"
        current.setdefault(key.strip(), []).append(value.strip())
    return sections


@pytest.mark.parametrize("path", UNITS, ids=lambda p: p.name)
def test_systemd_unit(path):
    unit = parse_unit(path)
    assert set(unit) == {"Unit", "Service", "Install"}
    svc = unit["Service"]
    argv = shlex.split(svc["ExecStart"][0])
    assert argv[0] == "/opt/consensus-swarm/.venv/bin/swarm"
    values = check_swarm_command(argv[1:], path.name)
    for key, value in {"NoNewPrivileges": "yes", "ProtectSystem": "strict", "User": "swarm",
                       "WorkingDirectory": "/etc/swarm", "PrivateTmp": "yes"}.items():
        assert svc.get(key) == [value], f"{path.name}: {key}={value}"
    assert unit["Install"]["WantedBy"] == ["multi-user.target"]
    sub = argv[1]
    if sub == "router":
        assert "LoadCredential" not in svc
        return
    # the master secret (the coordinator) or the role's own credentials come as a systemd credential
    (cred,) = svc["LoadCredential"]
    cred_id, _, cred_path = cred.partition(":")
    if sub == "run":
        assert cred_path.startswith("/etc/swarm/secrets/")
        assert values["--secret-file"] == f"${{CREDENTIALS_DIRECTORY}}/{cred_id}"
    else:
        assert cred_path == {"agent": "/etc/swarm/credentials/agent-%i.cred", "env": "/etc/swarm/credentials/%i/env.cred"}[sub]
        assert values["--credentials"] == f"${{CREDENTIALS_DIRECTORY}}/{cred_id}"
    (state,) = svc["StateDirectory"]
    written = values.get("--state-dir") or values["--out"]
    assert written.startswith((f"%S/{state}/", f"%S/{state.split('/')[0]}/")), written
    if sub in {"agent", "env"}:
        assert svc["Restart"] == ["on-failure"]
    if sub == "agent":
        assert values["--id"] == "%i"
    if sub in {"env", "run"}:
        assert values.get("--run", values.get("--run-id")) == "%i", "instance = run id"


def test_the_run_unit_is_hardened_and_stops_restarting():
    """swarm-run@ used to run as root without hardening and restart forever."""
    unit = parse_unit(DEPLOY / "swarm-run@.service")
    svc = unit["Service"]
    for key, value in {"User": "swarm", "NoNewPrivileges": "yes", "ProtectSystem": "strict", "ProtectHome": "yes",
                       "PrivateTmp": "yes", "ReadWritePaths": "/var/lib/swarm", "Restart": "on-failure"}.items():
        assert svc.get(key) == [value], f"swarm-run@.service: {key}={value}"
    assert int(unit["Unit"]["StartLimitBurst"][0]) <= 10 and int(unit["Unit"]["StartLimitIntervalSec"][0]) > 0


def test_systemd_units_verify(tmp_path):
    """systemd-analyze verify finds no unknown key or bad value (the swarm path pointed at this venv's)."""
    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        pytest.skip("systemd-analyze is not installed here; the units were only parsed")
    swarm = str(Path(sys.executable).with_name("swarm"))
    names = []
    for path in UNITS:
        name = path.name.replace("@.", "@demo." if "coordinator" in path.name or "env" in path.name else "@3.")
        (tmp_path / name).write_text(path.read_text().replace("/opt/consensus-swarm/.venv/bin/swarm", swarm))
        names.append(str(tmp_path / name))
    r = subprocess.run(
        [analyze, "verify", "--man=no", *names], check=False, capture_output=True, text=True, timeout=60, cwd=tmp_path
    )
    problems = [line for line in (r.stdout + r.stderr).splitlines()
                if re.search(r"unknown|invalid|failed|ignoring|not executable", line, re.IGNORECASE)]
    assert not problems, "\n".join(problems)


# ------------------------------------------------------------------ kubernetes
def test_kubernetes_manifests():
    text = (DEPLOY / "k8s" / "swarm.yaml").read_text()
    docs = [d for d in yaml.safe_load_all(text) if d]
    kinds = {(d["kind"], d["metadata"]["name"]) for d in docs}
    assert {("Deployment", "swarm-router"), ("Service", "swarm-router"), ("Deployment", "swarm-env"),
            ("StatefulSet", "swarm-agent"), ("Job", "swarm-coordinator")} <= kinds
    made = set(re.findall(r"kubectl create (?:secret generic|configmap) ([a-z0-9-]+)", text))
    claims = {d["metadata"]["name"] for d in docs if d["kind"] == "PersistentVolumeClaim"}
    commands = {}
    for d in docs:
        if d["kind"] not in {"Deployment", "StatefulSet", "Job"}:
            continue
        spec = d["spec"]
        pod = spec["template"]
        if d["kind"] != "Job":
            assert spec["selector"]["matchLabels"].items() <= pod["metadata"]["labels"].items(), d["metadata"]["name"]
        volumes = {v["name"]: v for v in pod["spec"].get("volumes", [])}
        volumes.update({c["metadata"]["name"]: c for c in spec.get("volumeClaimTemplates", [])})
        assert pod["spec"]["securityContext"]["runAsNonRoot"] is True
        for v in volumes.values():
            ref = (v.get("secret") or {}).get("secretName") or (v.get("configMap") or {}).get("name")
            assert ref is None or ref in made, f"{ref}: not among the kubectl create commands of the header"
            claim = (v.get("persistentVolumeClaim") or {}).get("claimName")
            assert claim is None or claim in claims
        (container,) = pod["spec"]["containers"]
        for m in container["volumeMounts"]:
            assert m["name"] in volumes, f"{d['metadata']['name']}: no volume {m['name']}"
        if container.get("command") == ["/bin/sh", "-c"]:
            script = container["args"][0]
            found = [swarm_argv(words) for line in script.splitlines() for words in shell_commands(line)]
            (argv,) = [a for a in found if a is not None]
        else:
            argv = container["args"]
        values = check_swarm_command(argv, f"{d['kind']} {d['metadata']['name']}")
        commands[d["kind"], argv[0]] = (values, d)
        if argv[0] == "run":
            assert values["--secret-file"] == "/run/swarm/run.secret"
            assert "cp /etc/swarm/run-secret/run.secret /run/swarm/run.secret" in container["args"][0]
        elif argv[0] != "router":  # the env and the agents: their role's credentials, never the master
            assert values["--credentials"] == "/run/swarm/credentials"
            assert "swarm-run-secret" not in {(v.get("secret") or {}).get("secretName") for v in volumes.values()}
        if argv[0] != "router":
            assert values["--connect"] == "tls/swarm-router:7447"
        if argv[0] == "env":  # its checkpoints survive a rescheduled pod
            assert "claimName" in (volumes["state"].get("persistentVolumeClaim") or {}), "the env's state is on a claim"
    agents_values, agents = commands["StatefulSet", "agent"]
    assert agents_values["--id"] == "${HOSTNAME##*-}"
    run_values, _ = commands["Job", "run"]
    assert run_values["--spawn"] == "none"
    assert int(run_values["--agents"]) == agents["spec"]["replicas"]


# ------------------------------------------------------------------ the walk-through
def test_readme_commands_use_the_real_cli():
    """Every `swarm ...` command in deploy/README.md's code blocks is a real subcommand with real flags."""
    text = (DEPLOY / "README.md").read_text()
    blocks = re.findall(r"```\n(.*?)```", text, re.DOTALL)
    seen = set()
    for block in blocks:
        for line in block.replace("\\\n", " ").splitlines():
            for words in shell_commands(line):
                if words[0] == "swarm":
                    check_swarm_command(words[1:], f"README: {' '.join(words)}")
                    seen.add(words[1])
    assert {"router", "secret", "agent", "run", "status"} <= seen, seen
    assert "zenohd -c $REPO/deploy/zenoh/zenohd.json5" in text


DOCS = [DEPLOY.parent / "README.md", *sorted((DEPLOY.parent / "docs").glob("*.md"))]


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_every_documented_command_uses_the_real_cli(path):
    """Every `swarm ...` line in the code blocks of the README and of docs/ is a real subcommand with real flags."""
    text = path.read_text()
    for block in re.findall(r"```bash\n(.*?)```", text, re.DOTALL):
        for line in block.replace("\\\n", " ").splitlines():
            for words in shell_commands(line.split("#")[0]):
                if words and words[0] == "swarm":
                    check_swarm_command(words[1:], f"{path.name}: {' '.join(words)}", allowed=None)


def test_the_cli_reference_is_current():
    from consensus_swarm.swarm import clidoc

    assert (DEPLOY.parent / "docs" / "cli.md").read_text() == clidoc.render(), "run python -m consensus_swarm.swarm.clidoc"
