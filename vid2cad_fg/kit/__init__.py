"""The experiment kit: the simulator (:mod:`.synth`), the benchmark runner (:mod:`.bench`),
bootstrap intervals, threshold curves, their plots and the fuzzer.

The runtime library never imports this package (tests/test_layering.py checks it); only the
command line's ``synth`` and ``bench`` sub-commands, the tools and the tests do.
"""
