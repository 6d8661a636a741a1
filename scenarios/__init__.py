"""mudeca.scenarios: the application around the loop -- files in, runs, results out.

Each subpackage does one job: ``io`` (the file formats, validated at the boundary),
``simulation`` (scenario files and the bias-aware simulator), ``evaluation`` (scoring runs
against the simulator's truth: metrics, Monte Carlo, ``run``, ``compare``), ``figures``
(matplotlib) and ``cli`` (the ``mudeca`` command line: argparse and printing only).
"""
