"""Retargeting SMPL-family humans to robots (the Unitree G1), keeping hand-object contact and planted feet.

Public API (heavy imports stay inside the modules):

* :func:`interprior.retarget.pipeline.retarget_file` ``(src, out, cfg=None, *, jobs=1, executor="local",
  report=None)`` -> report dict: a whole reference file through ``interprior.jobs`` (``interprior retarget``);
* :func:`interprior.retarget.pipeline.retarget_sequences` ``(seqs, body_names, meshes, cfg=None, grids=None)`` ->
  ``[Retargeted(sequence, metrics, seconds)]``: in memory, all sequences solved as one batch;
* :class:`interprior.retarget.pipeline.RetargetConfig` (``scaling``, ``targets``, ``solver`` sub-configs);
* :mod:`interprior.retarget.keypoints` (the keypoint map table), :mod:`interprior.retarget.scaling`,
  :mod:`interprior.retarget.solver` (batched Gauss-Newton), :mod:`interprior.retarget.kinematics` (batched FK and
  analytic Jacobians), :mod:`interprior.retarget.baseline_gmr` (GMR-style mink baseline);
* :func:`interprior.retarget.metrics.retarget_metrics`, :func:`~interprior.retarget.metrics.robot_metrics`,
  :func:`~interprior.retarget.metrics.file_metrics`, :func:`~interprior.retarget.metrics.add_to_validation`.

See docs/retarget.md.
"""
