"""Privileged tools: they read ground truth (the simulator's exact state) and so stand outside
``services/``, whose implementations work from sensing alone. The counterfactual labeller and
the oracle ranker are for data and measurement, never part of the default stack."""
