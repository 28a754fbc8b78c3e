"""Flat-shaded box meshes for the EGL renderer.

PyBullet's ``GEOM_BOX`` visual is drawn by the eglRenderer plugin from one cube mesh with
a normal per corner (the mean of the three faces'), interpolated across each face. On a
thin box such as the target board those normals lean far off the face's own, so a face
lit by the directional light comes out as a cone of shades around its centre (grey levels
97 to 255 on the paper board at s*, where TinyRenderer gives one level), and the intensity
moments of a dot on that board move by up to 0.3 px. A box written as a Wavefront OBJ with
one normal per face is drawn with the same light as a plane: one grey level per face.
The dots are flat discs (:func:`disc_obj`), not cylinders: a cylinder's side wall in front
of the board adds a dark crescent on the side the camera sees, which moved the dots'
centres by about 0.1 px at the paper's viewing angles. In-memory meshes (``vertices=``)
do not reach the plugin (it only loads files), so every mesh is a file in the plant's
temporary directory.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

#: the six faces as (axis, sign): the face at ``sign * half[axis]``, its normal along ``axis``
_FACES = ((0, +1), (0, -1), (1, +1), (1, -1), (2, +1), (2, -1))
_CORNERS = ((-1, -1), (1, -1), (1, 1), (-1, 1))
#: sides of a disc's polygon: its area is 0.04 % below the circle's, its centroid exact
DISC_SIDES = 256


def box_obj(half: tuple[float, float, float], centre: tuple[float, float, float]) -> str:
    """The OBJ text of an axis-aligned box with half extents ``half`` [m] about ``centre``
    [m]: 24 vertices, one normal per face, each face as two triangles wound both ways (so
    that neither the winding convention nor back-face culling can drop a face)."""
    lines: list[str] = []
    for f, (axis, sign) in enumerate(_FACES):
        a, b = (i for i in range(3) if i != axis)
        for ca, cb in _CORNERS:
            p = [0.0, 0.0, 0.0]
            p[axis], p[a], p[b] = sign * half[axis], ca * half[a], cb * half[b]
            lines.append("v {:.9f} {:.9f} {:.9f}".format(*(p[i] + centre[i] for i in range(3))))
        n = [0, 0, 0]
        n[axis] = sign
        lines.append("vn {} {} {}".format(*n))
        v, k = 4 * f + 1, f + 1
        for tri in ((0, 1, 2), (0, 2, 3), (0, 2, 1), (0, 3, 2)):
            lines.append("f " + " ".join(f"{v + i}//{k}" for i in tri))
    return "\n".join(lines) + "\n"


def disc_obj(radius: float, sides: int = DISC_SIDES) -> str:
    """The OBJ text of a flat disc of ``radius`` [m] in the plane z = 0 about the origin,
    normal -z (towards the camera in the target frame): a regular polygon of ``sides``
    sides whose vertices lie on the circle, as a fan about the centre, wound both ways."""
    lines = ["v 0 0 0"]
    for i in range(sides):
        a = 2.0 * math.pi * i / sides
        lines.append(f"v {radius * math.cos(a):.9f} {radius * math.sin(a):.9f} 0")
    lines.append("vn 0 0 -1")
    for i in range(sides):
        b, c = 2 + i, 2 + (i + 1) % sides
        lines.append(f"f 1//1 {b}//1 {c}//1")
        lines.append(f"f 1//1 {c}//1 {b}//1")
    return "\n".join(lines) + "\n"


def write_mesh(folder: Path, text: str) -> Path:
    """``text`` written once into ``folder`` as an OBJ named by its digest [path]."""
    path = folder / f"mesh-{hashlib.sha1(text.encode()).hexdigest()[:16]}.obj"
    if not path.exists():
        path.write_text(text, encoding="utf-8")
    return path


def box_file(folder: Path, half: tuple[float, ...], centre: tuple[float, ...]) -> Path:
    """:func:`box_obj` written once into ``folder`` (:func:`write_mesh`) [path]."""
    return write_mesh(folder, box_obj((float(half[0]), float(half[1]), float(half[2])),
                                      (float(centre[0]), float(centre[1]), float(centre[2]))))
