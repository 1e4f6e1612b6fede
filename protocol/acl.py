"""A router's access control for runs across hosts: one Zenoh user per role of a run, and what each may do.

Every role of run ``R`` logs in to the router as its own Zenoh user, ``R.<role>`` (``R.env``,
``R.agent-3``, ``R.coordinator``, ``R.operator``), with a password derived from the run's master
secret (:func:`role_login`; the role's credentials carry it). :func:`access_control` gives the
router's ``access_control`` section for the run: default deny; every member of the run may
receive anything under ``swarm/R/`` (frames are authenticated end to end, :mod:`protocol.auth`)
and subscribe to it; what each role may *send* is its own keys only:

============  ==============================================================================
role          publishes (put), declares, queries
============  ==============================================================================
coordinator   ``control``; answers (queryable, reply) ``command`` and ``join``; its token
env           ``env/**``, ``hello``, ``failure``; queries ``join``; its token
agent i       ``agent/i/**``, ``hello``, ``failure``; queries ``join``; its token
operator      queries ``command``
============  ==============================================================================

So at the transport level already an agent cannot publish on another agent's keys, on the
environment's or the coordinator's, nor on another run's. ``swarm credentials acl`` writes the
section and the router's user dictionary; ``swarm router --acl FILE`` (repeatable, one file per
run) installs them.
"""

from __future__ import annotations

import hmac

from consensus_swarm.runtime.roles import COORDINATOR, ENV, OPERATOR, agent, file_name

# What the router may pass on to a member (egress): the messages, and the declarations of the
# others (a declared publisher only sends once it has heard of a matching subscriber).
RECEIVE = ["put", "query", "reply", "liveliness_token", "declare_subscriber", "declare_queryable",
           "declare_liveliness_subscriber", "liveliness_query"]


def role_user(run_id: str, role: str) -> str:
    """The Zenoh user of ``role`` in run ``run_id`` at a router."""
    return f"{run_id}.{file_name(role)}"


def role_login(master: bytes, run_id: str, role: str) -> tuple[str, str]:
    """The Zenoh user and password of ``role`` in run ``run_id`` at a router."""
    password = hmac.digest(master, f"swarm/zenoh-login/{run_id}/{role}".encode(), "sha256").hex()
    return role_user(run_id, role), password


def roles_with_logins(agents: int) -> list[str]:
    return [COORDINATOR, ENV, OPERATOR, *(agent(i) for i in range(agents))]


def users_lines(master: bytes, run_id: str, agents: int) -> list[str]:
    """The router's dictionary lines (``user:password``) of every role of the run."""
    return [":".join(role_login(master, run_id, role)) for role in roles_with_logins(agents)]


def _sends(run_id: str, role: str) -> list[tuple[str, list[str], list[str]]]:
    """(rule name, messages, key expressions) that ``role`` may send to the router (ingress)."""
    root = f"swarm/{run_id}"
    alive = [f"{root}/alive/{role}/*"]
    if role == COORDINATOR:
        return [("put", ["put"], [f"{root}/control"]),
                ("serve", ["declare_queryable", "reply"], [f"{root}/command", f"{root}/join"]),
                ("token", ["liveliness_token"], alive)]
    if role == OPERATOR:
        return [("ask", ["query"], [f"{root}/command"])]
    own = [f"{root}/env/**"] if role == ENV else [f"{root}/{role}/**"]
    return [("put", ["put"], [*own, f"{root}/hello", f"{root}/failure"]),
            ("join", ["query"], [f"{root}/join"]),
            ("token", ["liveliness_token"], alive)]


def access_control(run_id: str, agents: int) -> dict:
    """The ``access_control`` rules, subjects and policies of one run (see the module docstring)."""
    root = f"swarm/{run_id}"
    members = [role_user(run_id, role) for role in roles_with_logins(agents)]
    rules = [
        {"id": f"{run_id}.receive", "permission": "allow", "flows": ["egress"], "messages": RECEIVE, "key_exprs": [f"{root}/**"]},
        {"id": f"{run_id}.listen", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"], "key_exprs": [f"{root}/**"]},
    ]
    subjects = [{"id": f"{run_id}.members", "usernames": members}]
    policies = [
        {"id": f"{run_id}.members", "rules": [f"{run_id}.receive", f"{run_id}.listen"], "subjects": [f"{run_id}.members"]}
    ]
    for role in roles_with_logins(agents):
        user = role_user(run_id, role)
        ids = []
        for name, messages, keys in _sends(run_id, role):
            ids.append(f"{user}.{name}")
            rules.append({"id": ids[-1], "permission": "allow", "flows": ["ingress"], "messages": messages, "key_exprs": keys})
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"id": user, "rules": ids, "subjects": [user]})
    return {"rules": rules, "subjects": subjects, "policies": policies}


def merged(sections: list[dict]) -> dict:
    """The router's whole ``access_control`` for several runs: default deny, every run's policies."""
    out: dict = {"enabled": True, "default_permission": "deny", "rules": [], "subjects": [], "policies": []}
    for section in sections:
        for k in ("rules", "subjects", "policies"):
            out[k] += section.get(k, [])
    ids = [r["id"] for r in out["rules"]]
    if len(ids) != len(set(ids)):
        raise ValueError("--acl: two files for the same run")
    return out
