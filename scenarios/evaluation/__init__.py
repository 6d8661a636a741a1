"""mudeca.scenarios.evaluation: scoring against the simulator's truth (evaluation only).

The only code that reads ``truth_*``: ``truth`` (true relative biases, truth-associated
CRLB), ``metrics`` and ``run_metrics`` (errors, convergence, association accuracy),
``fused`` (fused-plot errors), ``montecarlo`` and ``compare`` (seeded Monte Carlo),
``run`` (``mudeca run``) and ``simulated`` (the files ``mudeca simulate`` writes).
"""
