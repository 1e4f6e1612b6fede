name: ring-5
description: ring graph of 5 agents
agents: 5
edges:
  - [0, 1]
  - [0, 4]
  - [1, 2]
  - [2, 3]
  - [3, 4]
