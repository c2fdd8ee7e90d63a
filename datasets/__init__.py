"""Dataset converters: OMOMO, BEHAVE, HODome, InterAct, InterMimic -> canonical references (``docs/datasets.md``).

Public API (import lazily; nothing heavy is imported here):

* ``interprior.datasets.cli.convert_dataset(dataset, src, out, options=None, *, jobs=1, executor="local",
  progress=True) -> interprior.jobs.JobReport`` — the whole job behind ``interprior convert``.
* ``interprior.datasets.common``: ``ConvertOptions``, ``get_converter(name) -> Converter`` with
  ``.discover(src, options) -> list[SourceItem]`` and ``.convert(item, options) -> Converted`` (pure: sequences +
  canonical object meshes), ``REGISTRY``.
* ``interprior.datasets.intermimic``: ``load_tensor(path)``, ``convert_tensor(arr, path, options, mesh_path, ...)``,
  ``to_tensor(seq)`` (back to the (T, 591) layout), ``finger_defect(body_pos)``, ``repair_fingers(...)``.
* ``interprior.datasets.assemble``: ``make_sequence(...)``, ``hinge_angles(body_quat)``, ``humanoid_embodiment()``.
* ``interprior.datasets.fixtures``: synthetic source trees with known ground truth (tests, benchmarks, demo).
"""
