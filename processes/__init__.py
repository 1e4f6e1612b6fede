"""The processes of a swarm run besides its coordinator: the environment (``swarm env``) and the
agents (``swarm agent --id I``). Each is a thin shell that moves messages over the bus and calls
the very code the in-process runner calls: the world and the rollout (:mod:`environment`), the
learner and its episode generators (:mod:`agent`)."""
