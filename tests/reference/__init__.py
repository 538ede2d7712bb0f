"""Test oracles: plain numpy twins of the compiled kernels of ``src/`` (issue 9, item 4).

They live here, not in ``src/``: the package ships one implementation of each piece, and the
tests compare it with the oracle to a stated tolerance (``tests/_tolerance.py``), not bit
for bit. ``estimation`` holds the estimation side's oracles.
"""
