"""``interprior embodiment list`` and ``interprior embodiment export NAME --out model.xml [--betas ...]``."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def export_mjcf(name: str, out: str | Path, betas: list[float] | None = None, floor: bool = False) -> Path:
    """Write embodiment ``name`` as a standalone MJCF at ``out`` (atomically) and its resolved record beside it
    (``<out>.json``: names, subsets, PD table, betas). Returns the MJCF path."""
    import mujoco
    import numpy as np

    from interprior.atomic import atomic_write_text
    from interprior.embodiments import get_embodiment

    emb = get_embodiment(name)
    spec = emb.build_spec(None if not betas else np.asarray(betas, dtype=np.float64))
    if floor:
        spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[10, 10, 0.1])
    spec.compile()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, spec.to_xml())
    record = {
        "embodiment": emb.name, "kind": emb.kind, "betas": betas, "floor": floor, "mujoco": mujoco.__version__,
        "body_names": list(emb.body_names), "parents": [int(p) for p in emb.parents], "dof_names": list(emb.dof_names),
        "key_bodies": list(emb.key_bodies), "contact_bodies": list(emb.contact_bodies),
        "hand_bodies": list(emb.hand_bodies), "fingertip_bodies": list(emb.fingertip_bodies),
        "foot_bodies": list(emb.foot_bodies), "pd": emb.pd.to_dict(),
    }  # fmt: skip
    atomic_write_text(out.with_suffix(out.suffix + ".json"), json.dumps(record, indent=1))
    return out


def register(app: typer.Typer) -> None:
    group = typer.Typer(help="Simulated embodiments (SMPL-X humanoid, Unitree G1).", no_args_is_help=True)

    @group.command("list")
    def list_cmd() -> None:
        """List the registered embodiments with their body/DoF counts."""
        from rich.console import Console
        from rich.table import Table

        from interprior.embodiments import get_embodiment, list_embodiments

        table = Table("name", "kind", "bodies", "dofs", "actuators", "description")
        for name in list_embodiments():
            e = get_embodiment(name)
            table.add_row(name, e.kind, str(e.num_bodies), str(e.num_dofs), str(e.pd.num_actuators), e.description)
        Console().print(table)

    @group.command("export")
    def export_cmd(
        name: str = typer.Argument(..., help="embodiment name (see `interprior embodiment list`)"),
        out: Path = typer.Option(..., "--out", help="MJCF file to write"),
        betas: str = typer.Option("", "--betas", help="comma-separated shape betas (SMPL-X humanoid; needs model "
                                                      "files)"),
        floor: bool = typer.Option(False, "--floor/--no-floor", help="add a ground plane at z = 0"),
    ) -> None:
        """Write a standalone MJCF that mujoco.MjModel.from_xml_path loads (+ <out>.json with the resolved record)."""
        from interprior.errors import InputError

        try:
            values = [float(x) for x in betas.split(",") if x.strip()] if betas else None
        except ValueError as exc:
            raise InputError(None, "--betas", f"expected comma-separated numbers, got {betas!r}") from exc
        path = export_mjcf(name, out, values, floor)
        typer.echo(f"wrote {path}")

    app.add_typer(group, name="embodiment")
