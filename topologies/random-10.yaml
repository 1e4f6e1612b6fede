name: random-10
description: "random connected graph of 10 agents: spanning tree plus edges with p=0.2, seed 10"
agents: 10
edges:
  - [0, 1]
  - [0, 8]
  - [1, 2]
  - [1, 3]
  - [1, 4]
  - [2, 5]
  - [2, 7]
  - [3, 6]
  - [3, 7]
  - [4, 8]
  - [4, 9]
  - [6, 8]
  - [6, 9]
