"""One agent: its actor, critic and reward network, its learner and the consensus math."""
