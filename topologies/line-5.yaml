name: line-5
description: line graph of 5 agents
agents: 5
edges:
  - [0, 1]
  - [1, 2]
  - [2, 3]
  - [3, 4]
