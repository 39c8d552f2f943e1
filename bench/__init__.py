"""
Benchmarks of orientation_planner side by side with its peers (issue 5).

Run ``python -m bench.run [--quick]`` from the repository root; results go to ``bench/results``.
One module per measurement family (``speed``, ``smoothness``, ``real_motion``), shared metric
code in ``metrics``, a uniform adapter per method in ``peers``. See ``bench/README.md``.
"""
