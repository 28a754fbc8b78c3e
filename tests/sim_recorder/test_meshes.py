"""The flat-shaded OBJ meshes of the world: a box's faces and normals, a disc's area and
centre, and a mesh written once under its digest."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sim_recorder.meshes import DISC_SIDES, box_file, box_obj, disc_obj, write_mesh


def parse(text: str) -> tuple[np.ndarray, np.ndarray, list[list[tuple[int, int]]]]:
    """Vertices, normals and faces (1-based (vertex, normal) pairs) of an OBJ text."""
    v, n, f = [], [], []
    for line in text.splitlines():
        key, *rest = line.split()
        if key == "v":
            v.append([float(x) for x in rest])
        elif key == "vn":
            n.append([float(x) for x in rest])
        elif key == "f":
            f.append([(int(a), int(b)) for a, _, b in (x.split("/") for x in rest)])
    return np.array(v), np.array(n), f


def test_box_has_one_normal_per_face_and_both_windings() -> None:
    half, centre = (0.2, 0.1, 0.005), (0.01, -0.02, 0.0055)
    v, n, faces = parse(box_obj(half, centre))
    assert v.shape == (24, 3) and n.shape == (6, 3) and len(faces) == 24
    assert np.allclose(v.min(axis=0), np.subtract(centre, half))
    assert np.allclose(v.max(axis=0), np.add(centre, half))
    for tri in faces:
        (ia, na), (ib, nb), (ic, nc) = tri
        assert na == nb == nc
        normal = n[na - 1]
        # the face's three vertices lie in the plane the normal says
        axis = int(np.flatnonzero(normal)[0])
        side = centre[axis] + normal[axis] * half[axis]
        assert np.allclose(v[[ia - 1, ib - 1, ic - 1], axis], side)
    wound = {tuple(sorted(i for i, _ in t)): 0 for t in faces}
    for t in faces:  # every triangle appears twice, once per winding
        wound[tuple(sorted(i for i, _ in t))] += 1
    assert set(wound.values()) == {2}


def test_disc_area_and_centre() -> None:
    r = 0.02
    v, n, faces = parse(disc_obj(r))
    assert v.shape == (DISC_SIDES + 1, 3) and np.all(v[:, 2] == 0.0)
    assert np.allclose(n, [[0.0, 0.0, -1.0]])
    assert np.allclose(np.linalg.norm(v[1:, :2], axis=1), r)
    area, moment = 0.0, np.zeros(2)
    for tri in faces[::2]:  # one winding
        a, b, c = (v[i - 1, :2] for i, _ in tri)
        t = 0.5 * abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
        area += t
        moment += t * (a + b + c) / 3.0
    assert abs(area / (math.pi * r * r) - 1.0) < 5e-4
    assert np.all(np.abs(moment / area) < 1e-12)


def test_mesh_is_written_once_under_its_digest(tmp_path: Path) -> None:
    a = write_mesh(tmp_path, disc_obj(0.02))
    assert a.exists() and a.suffix == ".obj"
    stamp = a.stat().st_mtime_ns
    assert write_mesh(tmp_path, disc_obj(0.02)) == a and a.stat().st_mtime_ns == stamp
    assert write_mesh(tmp_path, disc_obj(0.03)) != a
    b = box_file(tmp_path, (1.0, 1.0, 0.01), (0.0, 0.0, -0.01))
    assert b.read_text(encoding="utf-8") == box_obj((1.0, 1.0, 0.01), (0.0, 0.0, -0.01))
