"""Every Zenoh key expression of the swarm, namespaced by run id: ``swarm/<run>/...``.

=================================  =====================  ==========================
key expression                     publisher              subscribers
=================================  =====================  ==========================
``swarm/<run>/control``            coordinator            environment, agents
``swarm/<run>/command``            queryable of the coordinator (status, inject, topology)
``swarm/<run>/join``               queryable of the coordinator (processes asking to join)
``swarm/<run>/hello``              environment, agents    coordinator
``swarm/<run>/env/state``          environment            agents
``swarm/<run>/env/episode``        environment            coordinator
``swarm/<run>/agent/<i>/action``   agent i                environment
``swarm/<run>/agent/<i>/params``   agent i                agent i's neighbours
``swarm/<run>/agent/<i>/report``   agent i                coordinator
``swarm/<run>/failure``            any process            coordinator
``swarm/<run>/alive/<role>/<n>``   liveliness token of coordinator, ``env``, ``agent/<i>``;
                                   ``n``: the epoch the process started in
=================================  =====================  ==========================
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Keys:
    run_id: str

    @property
    def root(self) -> str:
        return f"swarm/{self.run_id}"

    @property
    def control(self) -> str:
        return f"{self.root}/control"

    @property
    def command(self) -> str:
        return f"{self.root}/command"

    @property
    def join(self) -> str:
        return f"{self.root}/join"

    @property
    def hello(self) -> str:
        return f"{self.root}/hello"

    @property
    def state(self) -> str:
        return f"{self.root}/env/state"

    @property
    def episode(self) -> str:
        return f"{self.root}/env/episode"

    @property
    def failure(self) -> str:
        return f"{self.root}/failure"

    def action(self, agent: int | str) -> str:
        return f"{self.root}/agent/{agent}/action"

    def params(self, agent: int | str) -> str:
        return f"{self.root}/agent/{agent}/params"

    def report(self, agent: int | str) -> str:
        return f"{self.root}/agent/{agent}/report"

    def alive(self, role: str, incarnation: int | str) -> str:
        return f"{self.root}/alive/{role}/{incarnation}"
