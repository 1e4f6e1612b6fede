name: star-5
description: star graph of 5 agents
agents: 5
edges:
  - [0, 1]
  - [0, 2]
  - [0, 3]
  - [0, 4]
