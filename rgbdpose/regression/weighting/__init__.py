"""How a method's kernel weights η (and, where learned, λ and the bandwidths) are obtained.

* ``closed_form``: the closed-form weightings by name (average, F-measure, centred alignment,
  alignf, M-measure).
* ``alignment``: the MKL literature's heuristics (alignf's QP, held-out-row alignment, PWMK, the
  one-standard-error rule).
* ``weightings``: the weighting object of a method's registry row, and the held-out errors a grid
  search reads from it.
* ``objectives``: the held-out loss, the marginal likelihood and the ranges of learned values.
* ``learned``: η (with λ and bandwidths) learned through the ridge solve.
* ``early_stopping``: the monitor split and the guarded descent of the end-to-end learners.
* ``ard``: one bandwidth per embedding dimension (``mkl-ard``).
* ``depth_branch``: the depth branch learned from the dHOG descriptor on (``mkl-depth-e2e``).

Imports ``heldout`` and ``ridge`` below it.
"""
