"""URDF export: one ``baseLink`` with explicit ``<inertial>``, the visual mesh, and one collision mesh per hull.

URDF is not MJCF, so it is written with ElementTree.  A ``<mujoco><compiler .../></mujoco>`` block keeps the mesh
paths (MuJoCo strips URDF paths by default).  Loading it in MuJoCo: a single-link URDF becomes a static body fused
into the world (docs/measurements.md §12); use :func:`load_urdf_spec`, which adds a free joint.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from interprior.assets_pipeline.asset import ObjectAsset


def _f(x) -> str:
    return " ".join(f"{float(v):.9g}" for v in x)


def urdf_text(asset: ObjectAsset, root: Path, density: float = 200.0, friction: float = 0.9) -> str:
    mass, com, inertia = asset.mass.at_density(density)
    robot = ET.Element("robot", name=asset.object_id)
    mj = ET.SubElement(robot, "mujoco")
    ET.SubElement(mj, "compiler", strippath="false", discardvisual="true", meshdir=".", balanceinertia="false")
    link = ET.SubElement(robot, "link", name="baseLink")
    ET.SubElement(link, "contact_coefficients", mu=f"{friction:g}")
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=_f(com), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=f"{mass:.9g}")
    ET.SubElement(inertial, "inertia", ixx=f"{inertia[0, 0]:.9g}", ixy=f"{inertia[0, 1]:.9g}", ixz=f"{inertia[0, 2]:.9g}",
                  iyy=f"{inertia[1, 1]:.9g}", iyz=f"{inertia[1, 2]:.9g}", izz=f"{inertia[2, 2]:.9g}")
    vis = ET.SubElement(link, "visual")
    ET.SubElement(vis, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(ET.SubElement(vis, "geometry"), "mesh", filename=str(asset.visual_mesh_path.relative_to(root)),
                  scale="1 1 1")
    for hp in asset.hull_paths:
        col = ET.SubElement(link, "collision", name=hp.stem)
        ET.SubElement(col, "origin", xyz="0 0 0", rpy="0 0 0")
        ET.SubElement(ET.SubElement(col, "geometry"), "mesh", filename=str(hp.relative_to(root)), scale="1 1 1")
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def write_urdf(asset: ObjectAsset, path: str | Path, density: float = 200.0, friction: float = 0.9) -> Path:
    path = Path(path)
    path.write_text(urdf_text(asset, path.parent, density, friction))
    return path


def load_urdf_spec(path: str | Path, free: bool = True):
    """``mujoco.MjSpec`` of an object URDF with a free joint on its link (so it is a dynamic body)."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(path))
    if free:
        spec.worldbody.first_body().add_freejoint()
    return spec
