"""Solving the NLP: IPOPT through casadi.nlpsol, compiled NLP functions, solver adapters for the benchmark."""

