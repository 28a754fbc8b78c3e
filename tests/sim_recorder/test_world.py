"""The PyBullet plant: truth vs s(0), dots where the truth says (to the perspective
centre of their ellipses), a board of one grey level, twist tracking, determinism, the
TinyRenderer fallback and the committed URDF."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from replay.config.scenario import Scenario, load_scenario
from replay.se3 import inv
from replay.stack.scene import build_scene
from sim_recorder import SimPlant, urdf_text
from sim_recorder.errors import SimError
from sim_recorder.urdf import URDF_PATH
from sim_recorder.world import DOT_RADIUS

ROOT = Path(__file__).resolve().parents[2]


def small_scenario(**sections: dict[str, object]) -> Scenario:
    """The paper scenario at 320x240, f = 300 px, features halved (the same geometry)."""
    sc = load_scenario(ROOT / "datasets" / "scenarios" / "paper.toml")
    half = {k: [0.5 * x for x in getattr(sc.target, k)]
            for k in ("desired_features", "initial_features")}
    return sc.replace(camera={"width": 320, "height": 240, "focal_px": 300.0}, target=half,
                      **sections)


@pytest.fixture(scope="module")
def plant() -> Iterator[SimPlant]:
    with SimPlant(small_scenario()) as pl:
        yield pl


def dot_centroids(img: np.ndarray, sc: Scenario) -> np.ndarray:
    """Centroids [px, paper frame] of the dark blobs (grey < 60, area >= 5 px)."""
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    contours, _ = cv2.findContours((grey < 60).astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    out = []
    for c in contours:
        m = cv2.moments(c)
        if m["m00"] >= 5:
            out.append((m["m10"] / m["m00"], m["m01"] / m["m00"]))
    return np.array(out) - np.array(sc.camera.centre)


def max_dot_error(img: np.ndarray, truth: np.ndarray, sc: Scenario) -> float:
    """Largest distance [px] from a true feature to the nearest dark blob."""
    blobs = dot_centroids(img, sc)
    assert len(blobs) == 4
    pts = truth.reshape(4, 2)
    return float(max(np.min(np.linalg.norm(blobs - q, axis=1)) for q in pts))


def test_first_frame_truth_is_s0(plant: SimPlant) -> None:
    obs = plant.observe(0, True)
    assert obs.truth is not None and obs.image is not None
    s0 = np.array(small_scenario().target.initial_features)
    assert np.sqrt(np.mean((obs.truth.features - s0) ** 2)) < 1.0
    assert obs.image.shape == (240, 320, 3) and obs.image.dtype == np.uint8
    assert obs.depths is not None and np.all(obs.depths > 0.5)
    assert obs.t_ns == 0 and plant.observe(3, False).t_ns == 300_000_000


def test_dots_rendered_at_truth(plant: SimPlant) -> None:
    obs = plant.observe(0, True)
    assert obs.image is not None and obs.truth is not None
    assert max_dot_error(obs.image, obs.truth.features, small_scenario()) < 1.5


def test_reference_image_shows_s_star(plant: SimPlant) -> None:
    s_star = np.array(small_scenario().target.desired_features)
    assert max_dot_error(plant.reference_image(), s_star, small_scenario()) < 1.5


def ellipse_centre(c: np.ndarray, n: np.ndarray, r: float, lam: float) -> np.ndarray:
    """Centre [px, paper frame] of the ellipse a disc (centre ``c`` and unit normal ``n``
    in the camera frame [m], radius ``r`` [m]) projects to: the conic through 720 projected
    rim points. It is not the projection of ``c`` (perspective moves it by ~0.07 px here)."""
    a = np.cross(n, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    th = np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False)
    rim = c + r * (np.outer(np.cos(th), a) + np.outer(np.sin(th), b))
    x, y = lam * rim[:, 0] / rim[:, 2], lam * rim[:, 1] / rim[:, 2]
    k = np.linalg.svd(np.column_stack([x * x, x * y, y * y, x, y, np.ones_like(x)]))[2][-1]
    return np.linalg.solve([[2 * k[0], k[1]], [k[1], 2 * k[2]]], [-k[3], -k[4]])


@pytest.mark.parametrize("renderer", ["egl", "tiny"])
def test_dots_are_discs_on_a_flat_board(renderer: str) -> None:
    """At s* (640x480, dots of radius 20 px) the board around the dots is one grey level
    and each dot's intensity centroid is within 0.1 px of its ellipse's centre. PyBullet's
    own box drew the board under EGL as a cone of grey levels (97-255) and the dots'
    cylinder walls added a crescent: the same centroids were up to 1.4 px off."""
    sc = load_scenario(ROOT / "datasets" / "scenarios" / "paper.toml")
    with SimPlant(sc, renderer=renderer) as pl:  # the recordings' EGL frames, not skipped
        grey = cv2.cvtColor(pl.render(pl.t_wc_desired), cv2.COLOR_BGR2GRAY).astype(float)
        t_ct = inv(pl.t_wc_desired) @ pl.t_wt
    pts = (t_ct[:3, :3] @ build_scene(sc).points_t.T).T + t_ct[:3, 3]
    lam, (cx, cy) = sc.camera.focal_px, sc.camera.centre
    for pc in pts:
        e = ellipse_centre(pc, t_ct[:3, 2], DOT_RADIUS, lam)
        half = int(1.6 * lam * DOT_RADIUS / pc[2])
        x0, y0 = round(float(e[0]) + cx) - half, round(float(e[1]) + cy) - half
        roi = grey[y0:y0 + 2 * half + 1, x0:x0 + 2 * half + 1]
        ring = np.concatenate([roi[0], roi[-1], roi[:, 0], roi[:, -1]])
        assert ring.max() - ring.min() <= 1.0  # the board: one level
        w = ring.max() - roi
        yy, xx = np.mgrid[0:roi.shape[0], 0:roi.shape[1]]
        centroid = np.array([(w * xx).sum(), (w * yy).sum()]) / w.sum() + [x0 - cx, y0 - cy]
        assert np.all(np.abs(centroid - e) < 0.1)


def test_tiny_renderer_fallback() -> None:
    with SimPlant(small_scenario(), renderer="tiny") as pl:
        assert pl.info()["renderer"] == "tiny"
        obs = pl.observe(0, True)
        assert obs.image is not None and obs.truth is not None
        assert max_dot_error(obs.image, obs.truth.features, small_scenario()) < 1.5


def test_background_only_egl_falls_back_to_tiny(monkeypatch: pytest.MonkeyPatch) -> None:
    """EGL loads but renders background only: the world is rebuilt for TinyRenderer
    (from the same URDF file, which must survive the reconnect)."""
    monkeypatch.setattr(SimPlant, "_probe", lambda self: False)
    with SimPlant(small_scenario(), renderer="auto") as pl:
        assert pl.info()["renderer"] == "tiny"
        obs = pl.observe(0, True)
        assert obs.image is not None and obs.truth is not None
        assert max_dot_error(obs.image, obs.truth.features, small_scenario()) < 1.5


def test_forward_twist_is_tracked() -> None:
    with SimPlant(small_scenario(), renderer="tiny") as pl:
        v = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
        t0 = pl.t_wc()
        for k in range(3):
            applied = pl.apply(k, v)
            assert applied.achieved is not None
            assert np.linalg.norm(applied.achieved - v) < 0.05 * np.linalg.norm(v)
        moved = (inv(t0) @ pl.t_wc())[:3, 3]
        assert moved[2] == pytest.approx(3 * 0.2 * 0.1, rel=0.05)
        assert np.linalg.norm(moved[:2]) < 0.002
        assert applied.power_w is not None and applied.power_w > 0
        assert applied.joint_velocities is not None and len(applied.joint_names) == 8


def test_general_twist_is_tracked() -> None:
    with SimPlant(small_scenario(), renderer="tiny") as pl:
        v = np.array([0.1, -0.1, 0.2, 0.1, -0.2, 0.3])
        for k in range(3):
            achieved = pl.apply(k, v).achieved
            assert achieved is not None
            assert np.linalg.norm(achieved - v) < 0.05 * np.linalg.norm(v)


def test_deterministic_with_disturbances() -> None:
    sc = small_scenario(disturbance={"velocity_noise": 0.02, "push_step": 1, "push_steps": 2,
                                     "push_velocity": [0.1, -0.05, 0.0]},
                        noise={"image_sigma": 3.0, "blur_px": 0.8})
    runs = []
    for _ in range(2):
        with SimPlant(sc) as pl:
            frames, poses = [], []
            for k in range(4):
                obs = pl.observe(k, True)
                frames.append(obs.image)
                pl.apply(k, np.array([0.05, 0.0, 0.2, 0.0, 0.1, 0.0]))
                poses.append(pl.t_wc())
            runs.append((frames, poses))
    for a, b in zip(runs[0][0], runs[1][0], strict=True):
        assert np.array_equal(a, b)
    for a, b in zip(runs[0][1], runs[1][1], strict=True):
        assert np.array_equal(a, b)


def test_two_plants_coexist(plant: SimPlant) -> None:
    with SimPlant(small_scenario(), renderer="tiny") as other:
        other.apply(0, np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0]))
        assert not np.allclose(other.t_wc(), plant.t_wc())
        obs = plant.observe(0, True)
        assert obs.truth is not None
        assert np.array_equal(obs.truth.t_wc, plant.t_wc())


def test_bad_inputs_raise(plant: SimPlant) -> None:
    with pytest.raises(SimError, match="renderer"):
        SimPlant(small_scenario(), renderer="vulkan")
    with pytest.raises(ValueError, match="6 finite"):
        plant.apply(0, np.array([0.0, 1.0]))


def test_info(plant: SimPlant) -> None:
    info = plant.info()
    assert info["plant"] == "sim" and info["renderer"] in ("egl", "tiny")
    assert info["urdf"] == "youbot.urdf" and info["pybullet"]


def test_committed_urdf_matches_generator() -> None:
    assert URDF_PATH.read_text(encoding="utf-8") == urdf_text(), (
        "the packaged URDF is stale: write urdf_text() to sim_recorder/urdf/youbot.urdf")


def test_rates_are_the_formulas_bits(plant: SimPlant) -> None:
    """``_rates`` (constant matrices made once, the camera rotation alone) against the
    weighted DLS written out as its docstring reads, at random joints and twists."""
    import pybullet as p

    from sim_recorder import world

    def literal(pl: SimPlant, v: np.ndarray) -> np.ndarray:
        q = [float(x) for x in pl._q]
        lin, ang = p.calculateJacobian(pl._robot, pl._cam, [0.0, 0.0, 0.0], q,
                                       [0.0] * len(q), [0.0] * len(q),
                                       physicsClientId=pl._cid)
        r_cw = pl.t_wc()[:3, :3].T
        jac = np.vstack([r_cw @ np.asarray(lin), r_cw @ np.asarray(ang)])
        n = len(pl._q)
        free, qdot = np.ones(n, dtype=bool), np.zeros(n)
        w_half = 1.0 / np.sqrt(world.WEIGHTS)
        for _ in range(3):
            js = jac * (free * w_half)
            y = js.T @ np.linalg.solve(js @ js.T + world.MU**2 * np.eye(6), v)
            home = world.HOME_GAIN * (pl._q_home - pl._q) * free
            home[:3] = 0.0
            y_null = (np.eye(n) - np.linalg.pinv(js, rcond=1e-6) @ js) @ (home / w_half)
            qdot = (y + y_null) * w_half * free
            if np.any(np.abs(qdot) > pl._vmax):
                qdot = y * w_half * free
            blocked = ((pl._q <= pl._lo + 1e-9) & (qdot < 0)) | (
                (pl._q >= pl._hi - 1e-9) & (qdot > 0))
            if not np.any(blocked & free):
                break
            free &= ~blocked
        ratio = float(np.max(np.abs(qdot) / pl._vmax))
        return qdot / ratio if ratio > 1.0 else qdot

    rng = np.random.default_rng(7)
    home = plant._q.copy()
    try:
        for _ in range(40):
            plant._set_q(np.clip(home + rng.normal(0.0, 0.3, home.size), plant._lo, plant._hi))
            v = rng.normal(0.0, 0.3, 6)
            assert plant._rates(v).tobytes() == literal(plant, v).tobytes()
    finally:
        plant._set_q(home)


def test_realised_twists_are_what_apply_achieves_without_moving() -> None:
    """The plant's kinematic model of a plan (no disturbance in this scenario): the twists
    :meth:`SimPlant.apply` then achieves, step by step; asking moves nothing."""
    with SimPlant(small_scenario(), renderer="tiny") as pl:
        seq = np.array([[0.05, -0.1, 0.2, 0.1, -0.2, 0.3], [0.0, 0.3, 0.0, 0.0, 0.0, 0.4],
                        [0.4, 0.0, -0.2, 0.0, 0.5, 0.0]])
        t0, q0 = pl.t_wc(), pl.observe(0, False).truth
        got = pl.realised_twists(0, seq)
        assert got is not None and got.shape == (3, 6)
        assert np.array_equal(pl.t_wc(), t0)
        assert q0 is not None and np.array_equal(pl.observe(0, False).truth.features, q0.features)
        for k, v in enumerate(seq):
            achieved = pl.apply(k, v).achieved
            assert achieved is not None
            assert np.allclose(got[k], achieved, rtol=0.0, atol=1e-12), k


def _finite_difference_map(pl: SimPlant, h: float = 1e-2) -> np.ndarray:
    """Column i: (realised twist of h e_i - that of 0) / h, by the plant's own model (the
    realised twists come from PyBullet's link poses, good to about 1e-6: measured, the
    difference to the map is 1.1 at h = 1e-6, 1.5e-3 at 1e-3, 2.4e-4 to 9.3e-4 at 1e-2)."""
    rest = pl.realised_twists(0, np.zeros((1, 6)))
    assert rest is not None
    cols = []
    for i in range(6):
        got = pl.realised_twists(0, h * np.eye(6)[i : i + 1])
        assert got is not None
        cols.append((got[0] - rest[0]) / h)
    return np.array(cols).T


@pytest.mark.parametrize("straight", [False, True])
def test_actuation_map_is_the_realised_twist_to_first_order(straight: bool) -> None:
    """The OCP's map is what :meth:`SimPlant.apply` realises of a small command; with the
    arm straight (its elbow singularity) one direction is realised at almost nothing."""
    with SimPlant(small_scenario(), renderer="tiny") as pl:
        if straight:
            q = pl._q.copy()
            q[4:6] = 0.0  # the arm's second and third joints: straight
            pl._set_q(q)
        m = pl.actuation_map(0)
        assert m is not None and m.shape == (6, 6)
        np.testing.assert_allclose(m, _finite_difference_map(pl), atol=2e-3)
        eig = np.linalg.eigvalsh(0.5 * (m + m.T))
        assert eig.max() <= 1.0
        if straight:
            assert eig.min() < 0.05  # the singular direction
        else:
            assert eig.min() > 0.5  # home: every direction mostly realised


@pytest.mark.parametrize("straight", [False, True])
def test_joint_rate_map_is_what_the_rates_command(straight: bool) -> None:
    """The OCP's joint-rate rows: ``R V`` is the DLS part of :meth:`SimPlant._rates` (its
    rates for V less those for 0, the posture pull), exactly linear below the limits."""
    with SimPlant(small_scenario(), renderer="tiny") as pl:
        if straight:
            q = pl._q.copy()
            q[4:6] = 0.0
            pl._set_q(q)
        r = pl.joint_rate_map(0)
        assert r is not None and r.shape == (8, 6)
        rng = np.random.default_rng(4)
        for _ in range(5):
            v = rng.normal(0.0, 0.02, 6)
            np.testing.assert_allclose(r @ v, pl._rates(v) - pl._rates(np.zeros(6)),
                                       rtol=0.0, atol=1e-12)
