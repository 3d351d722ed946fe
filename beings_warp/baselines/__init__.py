"""The paper's baselines: exploration strategies (Directly, Frontier-based, Stubborn, Uniformly) and the table's rows
(methods: a scene prior with a strategy, and the ablations)."""
