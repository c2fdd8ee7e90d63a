"""``python -m interprior.assets_pipeline._coacd_worker IN.npz OUT.npz``: CoACD in its own process.

CoACD aborts the whole process on some inputs (``std::logic_error: unexpected code path``, seen on a
Minkowski-shrunk mesh); running it in a child turns that into an error the pipeline can handle.
"""

from __future__ import annotations

import json
import sys

import numpy as np


def main(src: str, dst: str) -> None:
    import coacd

    with np.load(src) as z:
        v, f, kwargs = z["vertices"], z["faces"], json.loads(str(z["kwargs"]))
    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(v, f), **kwargs)
    np.savez(dst, count=len(parts), **{f"hull_{i}": np.asarray(p[0], np.float64) for i, p in enumerate(parts)})


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
