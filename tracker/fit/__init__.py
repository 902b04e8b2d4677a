"""One frame's optimisation (layer L4): cost terms, Levenberg-Marquardt, the lost-limb search,
and the subject-shape fit.

- ``solver``: ``FrameSolver``, Levenberg-Marquardt / Gauss-Newton over the summed cost terms,
  joint limits by an active set, every step through ``pin.integrate``.
- ``residual_kernel``: the chamfer residuals of all views in one compiled call.
- ``keypoint_term``: the 2-D keypoint term.
- ``limbs``: the lost-limb test and grid search.
- ``shape_fit``: the subject's shape (radii, lengths) fitted to a few frames.

May import: L0-L3. Never ``tracker.ik``.
"""
