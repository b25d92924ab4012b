"""Learning: tile coding, Q functions, the TD(λ) update, the one learning step and the agents
(SARSA, Q, dSARSA, dQ, augmented-state SARSA, the hybrid)."""
