"""sgbake's benchmark suite: ``python -m benchmarks [--quick|--full] [--stage NAME] [--out DIR]``.

One module per stage (``lighting``, ``brdf``, ``visibility``, ``render``, ...), each with
``run(mode) -> dict`` in the shape documented in :mod:`benchmarks.harness` and ``README.md``.
"""
