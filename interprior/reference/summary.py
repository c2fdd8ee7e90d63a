"""Corpus statistics for ``interprior info``: read from attributes only (no arrays are loaded)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path


def corpus_summary(path: str | Path) -> dict:
    """Totals and per-dataset rows: sequences, frames, hours, subjects, objects, embodiments.

    Hours are ``sum(num_frames / fps) / 3600``.  Returns ``{"file": {...attrs}, "total": row, "datasets":
    {name: row}, "embodiments": {name: {"kind", "bodies"}}, "objects": n}``.
    """
    from interprior.reference.io import open_reference, read_attrs

    with open_reference(path) as ref:
        rows: dict[str, dict] = defaultdict(lambda: {"sequences": 0, "frames": 0, "seconds": 0.0, "subjects": set(),
                                                      "objects": set(), "embodiments": set(), "with_contact": 0})
        seqs = ref.h5["sequences"]
        for sid in ref.sequence_ids:
            g = seqs[sid]
            a = read_attrs(g)
            for key in (str(a.get("dataset", "")), "__total__"):
                r = rows[key]
                n = int(a.get("num_frames", 0))
                r["sequences"] += 1
                r["frames"] += n
                r["seconds"] += n / float(a.get("fps", ref.fps) or ref.fps)
                r["subjects"].add(str(a.get("subject", "")))
                if a.get("object_id"):
                    r["objects"].add(str(a["object_id"]))
                r["embodiments"].add(str(a.get("embodiment", "")))
                r["with_contact"] += int("contact" in g)
        embs = {k: {"kind": e.kind, "bodies": e.num_bodies} for k, e in ref.embodiments.items()}
        n_objects = len(ref.h5.get("objects", {}))
        attrs = ref.attrs

    def finish(r: dict) -> dict:
        return {"sequences": r["sequences"], "frames": r["frames"], "hours": r["seconds"] / 3600.0,
                "subjects": len(r["subjects"]), "objects": len(r["objects"]),
                "embodiments": sorted(r["embodiments"]), "with_contact": r["with_contact"]}

    total = finish(rows.pop("__total__")) if "__total__" in rows else finish(
        {"sequences": 0, "frames": 0, "seconds": 0.0, "subjects": set(), "objects": set(), "embodiments": set(),
         "with_contact": 0})
    return {"file": attrs, "total": total, "datasets": {k: finish(v) for k, v in sorted(rows.items())},
            "embodiments": embs, "objects": n_objects}
