"""How a method's hyperparameters are searched: the grid, learned MKL's scale search, the search objects.

* ``grid``: the bracketing grid axes and their limits, learned MKL's search of its visual scale.
* ``searches``: the search object of a method's registry row (configured, grid, learned, ARD,
  depth branch).
* ``sweep``: the kernel-weight sweep of the figures (test predictions at fixed η).

Imports ``weighting``, ``heldout`` and ``ridge`` below it.
"""
