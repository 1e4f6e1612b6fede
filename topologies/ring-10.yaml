name: ring-10
description: ring graph of 10 agents
agents: 10
edges:
  - [0, 1]
  - [0, 9]
  - [1, 2]
  - [2, 3]
  - [3, 4]
  - [4, 5]
  - [5, 6]
  - [6, 7]
  - [7, 8]
  - [8, 9]
