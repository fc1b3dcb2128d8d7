"""The benchmarks' harness: matching cases with known answers (``evaluation``) and the peers
the matcher is measured against (``baselines``: nearest neighbour, DTW).

Not part of the installed product: the benchmark scripts beside this folder and the test
suite import it (``tests/conftest.py`` puts ``benchmarks/`` on the path).
"""
