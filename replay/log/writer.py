"""Write a run's history as one ros2-profile MCAP file (CDR messages, zstd chunks with CRCs).

The file is written to ``path + ".partial"`` and renamed to ``path`` by :meth:`LogWriter.finish`
(after an fsync), so a file under its final name is always complete; a killed run leaves
the ``.partial`` file, which :func:`replay.log.open_log` reads up to its last complete chunk.
See ``docs/log-format.md`` for the topics.
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from replay.errors import LogError
from replay.log import cdr
from replay.log import schema as s
from replay.log.chunks import ChunkWriter
from replay.log.flatcdr import encode as flat
from replay.se3 import quat_from_matrix
from replay.types import Certificate, StepRecord

if TYPE_CHECKING:  # rosbags' type of its generated message classes
    from rosbags.typesys.store import MsgType

IMAGE_FORMATS = ("mono8", "png", "raw", "none")


def _f64(x: ArrayLike | None) -> NDArray[np.float64]:
    """A flat float64 copy of an array-like (empty for None)."""
    if x is None:
        return np.zeros(0, dtype=np.float64)
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(-1))


class LogWriter:
    """Writes StepRecords (and their frames) to ``path``, via ``path.partial``.

    ``meta`` is stored as the MCAP metadata record ``"stibvs"`` (string keys and values;
    ``format_version`` is added, and ``scenario_toml`` is taken from the ``scenario.toml``
    attachment when absent, and vice versa). ``attachments`` maps names to bytes.
    ``image_format`` is ``"mono8"`` (the frame's luminance, ``cv2.COLOR_BGR2GRAY`` as the
    trackers compute it, raw on ``/camera/image``: every tracker works on that gray image,
    the zstd chunks keep the file smaller than PNG, and reading a frame is a fraction of a
    millisecond), ``"png"`` (lossless colour, on ``/camera/image/compressed``), ``"raw"``
    (``bgr8``/``mono8`` as given, on ``/camera/image``) or ``"none"``. ``width``/``height`` [px] and
    ``focal_px`` [px] give the CameraInfo (published with every frame when ``focal_px`` is
    set; width/height default to the frame's). ``chunk_size`` [bytes] bounds what a kill loses.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        meta: dict[str, str],
        attachments: dict[str, bytes] | None = None,
        image_format: str = "png",
        force: bool = False,
        width: int | None = None,
        height: int | None = None,
        focal_px: float | None = None,
        chunk_size: int = 1 << 20,
    ) -> None:
        self.path = Path(path)
        self.partial_path = Path(str(self.path) + s.PARTIAL_SUFFIX)
        if image_format not in IMAGE_FORMATS:
            raise LogError(
                f"{self.path}: image format '{image_format}' is not one of {IMAGE_FORMATS}"
            )
        self._force = force
        if self.path.exists() and not force:
            raise LogError(f"{self.path}: exists, use --force")
        if self.partial_path.exists() and not force:
            raise LogError(
                f"{self.partial_path}: exists (another writer or a killed run), use --force"
            )
        meta, attachments = self._complete_meta(meta, dict(attachments or {}))
        self.image_format = image_format
        self.width, self.height, self.focal_px = width, height, focal_px
        #: totals over the run: frames encoded and their encode time [ms]
        self.frames = 0
        self.encode_ms_total = 0.0
        self.steps = 0
        self.messages = 0
        self._closed = False
        try:
            self._file: IO[bytes] = open(self.partial_path, "wb")  # noqa: SIM115 (closed in finish)
        except OSError as err:
            raise LogError(f"{self.partial_path}: cannot create: {err.strerror}") from err
        self._mcap = ChunkWriter(self._file, chunk_size=chunk_size)
        self._mcap.start(profile=s.PROFILE, library="stibvs")
        # metadata and attachments first: even a cut-off log carries its scenario
        self._mcap.add_metadata(s.METADATA_NAME, meta)
        for name, data in attachments.items():
            media = "application/toml" if name.endswith(".toml") else "application/octet-stream"
            if name.endswith(".urdf"):
                media = "application/xml"
            self._mcap.add_attachment(
                create_time=0, log_time=0, name=name, media_type=media, data=data
            )
        self._ts = s.typestore()
        self._channels: dict[str, int] = {}
        schema_ids: dict[str, int] = {}
        for topic, msgtype in s.TOPICS.items():
            if topic == s.T_IMAGE_PNG and image_format != "png":
                continue
            if topic == s.T_IMAGE_RAW and image_format not in ("raw", "mono8"):
                continue
            if topic == s.T_CERTIFICATE and meta.get("policy") not in ("certified", "event"):
                continue  # certificates come from the certified and event policies only
            if topic in (s.T_ACTUATION, s.T_ACTUATION_REST) and meta.get("actuation") != "plant":
                continue
            if topic == s.T_ACTUATION_MAP and meta.get("mpc_actuation") != "plant":
                continue  # the OCP's actuation map, only where the OCP uses one
            if topic == s.T_ACTUATION_RATES and meta.get("mpc_joint_rates") != "plant":
                continue  # the OCP's joint-rate rows, only where it has them
            if topic == s.T_MONITOR and meta.get("policy") != "event":
                continue  # the monitor runs in the event policy only
            if topic == s.T_CAMERA_INFO and (image_format == "none" or focal_px is None):
                continue
            if msgtype not in schema_ids:
                schema_ids[msgtype] = self._mcap.register_schema(
                    msgtype, s.SCHEMA_ENCODING, s.msgdef(msgtype)
                )
            self._channels[topic] = self._mcap.register_channel(
                topic, s.MESSAGE_ENCODING, schema_ids[msgtype]
            )
        self._file.flush()

    def _complete_meta(
        self, meta: dict[str, str], att: dict[str, bytes]
    ) -> tuple[dict[str, str], dict[str, bytes]]:
        out = {s.META_FORMAT: s.FORMAT_VERSION}
        for key, val in meta.items():
            if not isinstance(key, str) or not isinstance(val, str):
                raise LogError(f"{self.path}: metadata {key!r} must map a string to a string")
            out[key] = val
        for name, data in att.items():
            if not isinstance(data, bytes | bytearray):
                raise LogError(f"{self.path}: attachment {name!r} is not bytes")
        if s.META_SCENARIO in out and s.ATTACH_SCENARIO not in att:
            att[s.ATTACH_SCENARIO] = out[s.META_SCENARIO].encode("utf-8")
        elif s.ATTACH_SCENARIO in att and s.META_SCENARIO not in out:
            out[s.META_SCENARIO] = bytes(att[s.ATTACH_SCENARIO]).decode("utf-8", errors="replace")
        return out, {k: bytes(v) for k, v in att.items()}

    # -- messages ---------------------------------------------------------------------

    def _header(self, t_ns: int, frame: str) -> MsgType:
        t = self._ts.types
        stamp = t["builtin_interfaces/msg/Time"](
            sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000
        )
        return t[s.HEADER](stamp=stamp, frame_id=frame)

    def _put(self, topic: str, msg: MsgType | bytes, t_ns: int) -> None:
        """Publish ``msg`` (a rosbags message, or its CDR bytes) on ``topic``."""
        data = msg if isinstance(msg, bytes) else bytes(
            self._ts.serialize_cdr(msg, msg.__msgtype__))
        self._mcap.add_message(self._channels[topic], log_time=t_ns, data=data,
                               publish_time=t_ns)
        self.messages += 1

    def _twist(self, v: ArrayLike, t_ns: int) -> bytes:
        """A TwistStamped of ``v`` (6) [m/s, rad/s], camera frame, as CDR bytes."""
        a = _f64(v)
        if a.size != 6:
            raise LogError(f"{self.path}: a twist needs 6 values, got {a.size}")
        return cdr.twist_stamped(t_ns, s.FRAME_CAMERA, tuple(a.tolist()))

    def _pose(self, m: ArrayLike, t_ns: int) -> bytes:
        """A PoseStamped of the 4x4 pose ``m`` [m], world frame, as CDR bytes."""
        a = np.asarray(m, dtype=np.float64)
        q = quat_from_matrix(a)
        return cdr.pose_stamped(t_ns, s.FRAME_WORLD, tuple(a[:3, 3].tolist()),
                                tuple(np.asarray(q, dtype=np.float64).tolist()))

    def _image(self, image: NDArray[np.uint8], t_ns: int) -> float:
        """Publish one frame (and its CameraInfo); returns the encode time [ms] (PNG, or the
        gray conversion)."""
        t = self._ts.types
        img = np.ascontiguousarray(image, dtype=np.uint8)
        if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
            raise LogError(f"{self.path}: frame of shape {img.shape} is neither HxW nor HxWx3")
        h, w = img.shape[:2]
        enc_ms = 0.0
        if self.image_format == "png":
            t0 = time.perf_counter()
            ok, buf = cv2.imencode(".png", img)
            enc_ms = (time.perf_counter() - t0) * 1e3
            if not ok:
                raise LogError(f"{self.path}: PNG encode failed")
            self.frames += 1
            self.encode_ms_total += enc_ms
            msg = t[s.COMPRESSED_IMAGE](
                header=self._header(t_ns, s.FRAME_CAMERA),
                format="png",
                data=np.asarray(buf, np.uint8).reshape(-1),
            )
            self._put(s.T_IMAGE_PNG, msg, t_ns)
        else:
            if self.image_format == "mono8" and img.ndim == 3:
                t0 = time.perf_counter()
                img = np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
                enc_ms = (time.perf_counter() - t0) * 1e3
                self.encode_ms_total += enc_ms
            ch = 1 if img.ndim == 2 else 3
            msg = t[s.IMAGE](
                header=self._header(t_ns, s.FRAME_CAMERA),
                height=h,
                width=w,
                encoding="mono8" if ch == 1 else "bgr8",
                is_bigendian=0,
                step=w * ch,
                data=img.reshape(-1),
            )
            self.frames += 1
            self._put(s.T_IMAGE_RAW, msg, t_ns)
        if self.focal_px is not None:
            self._put(
                s.T_CAMERA_INFO, self._camera_info(self.width or w, self.height or h, t_ns), t_ns
            )
        return enc_ms

    def _camera_info(self, w: int, h: int, t_ns: int) -> MsgType:
        t = self._ts.types
        f = float(self.focal_px or 0.0)
        cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
        return t[s.CAMERA_INFO](
            header=self._header(t_ns, s.FRAME_CAMERA),
            height=h,
            width=w,
            distortion_model="plumb_bob",
            d=np.zeros(5),
            k=np.array([f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0]),
            r=np.eye(3).reshape(-1),
            p=np.array([f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0]),
            binning_x=0,
            binning_y=0,
            roi=t["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
            ),
        )

    # -- the public verbs -------------------------------------------------------------

    def add_step(self, rec: StepRecord, image: NDArray[np.uint8] | None = None) -> None:
        """Write every topic of one step, stamped with ``rec.t_ns`` [ns] (simulation time)."""
        if self._closed:
            raise LogError(f"{self.path}: add_step after finish/abort")
        t_ns = int(rec.t_ns)
        if t_ns < 0:
            raise LogError(f"{self.path}: step {rec.k} has negative time {t_ns} ns")
        try:
            self._add_step(rec, image, t_ns)
            self._file.flush()  # completed chunks reach the OS: a SIGKILL loses only the open chunk
        except LogError:
            raise
        except (OSError, ValueError, TypeError, KeyError, IndexError) as err:
            raise LogError(f"{self.partial_path}: cannot write step {rec.k}: {err}") from err
        self.steps += 1

    def _add_step(self, rec: StepRecord, image: NDArray[np.uint8] | None, t_ns: int) -> None:
        enc_ms = 0.0
        if image is not None and self.image_format != "none":
            enc_ms = self._image(image, t_ns)
        tr = rec.truth
        if tr is not None:
            self._put(s.T_CAMERA_POSE, self._pose(tr.t_wc, t_ns), t_ns)
            self._put(s.T_TARGET_POSE, self._pose(tr.t_wt, t_ns), t_ns)
        ap = rec.applied
        joints = ap is not None and (
            bool(ap.joint_names)
            or ap.joint_positions is not None
            or ap.joint_velocities is not None
        )
        if ap is not None and joints:
            js = cdr.joint_state(t_ns, "", tuple(ap.joint_names), _f64(ap.joint_positions),
                                 _f64(ap.joint_velocities), np.zeros(0))
            self._put(s.T_JOINTS, js, t_ns)
        self._put(s.T_CMD, self._twist(rec.command, t_ns), t_ns)
        if rec.received is not None:
            self._put(s.T_RECEIVED, self._twist(rec.received, t_ns), t_ns)
        if ap is not None and ap.achieved is not None:
            self._put(s.T_ACHIEVED, self._twist(ap.achieved, t_ns), t_ns)
        self._add_trigger_topics(rec, t_ns, enc_ms)
        for ev in rec.events:
            self._put(s.T_EVENTS, flat(s.EVENT, t_ns, "", dict(
                k=rec.k, kind=str(ev.kind), has_detail=ev.detail is not None,
                detail=ev.detail or "")), t_ns)
        step = flat(s.STEP, t_ns, "", dict(
            k=rec.k,
            t_ns=t_ns,
            triggered=bool(rec.triggered),
            frame_used=rec.track is not None and rec.track.status != "bad_image",
            has_truth=tr is not None,
            true_features=_f64(tr.features if tr else None),
            true_depths=_f64(tr.depths if tr else None),
            t_wc=_f64(tr.t_wc if tr else None),
            t_wt=_f64(tr.t_wt if tr else None),
            has_applied=ap is not None,
            has_achieved=ap is not None and ap.achieved is not None,
            has_power=ap is not None and ap.power_w is not None,
            power_w=float(ap.power_w) if ap is not None and ap.power_w is not None else 0.0,
            decode_ms=float(rec.decode_ms),
        ))
        self._put(s.T_STEP, step, t_ns)  # last: marks the step complete

    def _add_trigger_topics(self, rec: StepRecord, t_ns: int, enc_ms: float) -> None:
        k = rec.k
        tk = rec.track
        if tk is not None or rec.measured is not None or rec.depths is not None:
            msg = flat(s.FEATURES, t_ns, s.FRAME_CAMERA, dict(
                k=k,
                has_track=tk is not None,
                features=_f64(tk.features if tk else None),
                valid=np.array(tk.valid if tk else (), dtype=bool),
                status=tk.status if tk else "",
                ms=float(tk.ms) if tk else 0.0,
                cpu_ms=float(tk.cpu_ms) if tk else 0.0,
                has_measured=rec.measured is not None,
                measured=_f64(rec.measured),
                has_depths=rec.depths is not None,
                depths=_f64(rec.depths),
            ))
            self._put(s.T_FEATURES, msg, t_ns)
        mo = rec.monitor
        if mo is not None:
            msg = flat(s.FEATURES, t_ns, s.FRAME_CAMERA, dict(
                k=k, has_track=True, features=_f64(mo.features),
                valid=np.array(mo.valid, dtype=bool), status=mo.status, ms=float(mo.ms),
                cpu_ms=float(mo.cpu_ms), has_measured=False, measured=_f64(None),
                has_depths=False, depths=_f64(None)))
            self._put(s.T_MONITOR, msg, t_ns)
        pl = rec.plan
        if pl is not None:
            u = np.asarray(pl.inputs, dtype=np.float64)
            x = np.asarray(pl.states, dtype=np.float64)
            n = u.shape[0] if u.ndim == 2 else 0
            msg = flat(s.PLAN, t_ns, s.FRAME_CAMERA, dict(
                k=k,
                horizon=n,
                input_dim=u.shape[1] if u.ndim == 2 else u.size,
                state_dim=x.shape[1] if x.ndim == 2 else x.size,
                inputs=_f64(u),
                states=_f64(x),
                cost=float(pl.cost),
                cost_nominal=float(pl.cost_nominal),
                success=bool(pl.success),
                status=pl.status,
                iterations=int(pl.iterations),
                solve_ms=float(pl.solve_ms),
                cpu_ms=float(pl.cpu_ms),
                terminal_active=bool(pl.terminal_active),
                terminal_met=bool(pl.terminal_met),
                terminal_value=float(pl.terminal_value),
                fallback=pl.fallback,
                backend=pl.backend,
            ))
            self._put(s.T_PLAN, msg, t_ns)
        for topic, twists in ((s.T_ACTUATION, rec.realised),
                              (s.T_ACTUATION_REST, rec.realised_rest),
                              (s.T_ACTUATION_MAP, rec.actuation_map),
                              (s.T_ACTUATION_RATES, rec.rate_map)):
            if twists is not None and topic in self._channels:
                r = np.asarray(twists, dtype=np.float64)
                self._put(topic, flat(s.ACTUATION, t_ns, s.FRAME_CAMERA, dict(
                    k=k, horizon=r.shape[0], realised=_f64(r))), t_ns)
        dc = rec.decision
        if dc is not None:
            tm = dc.terms
            msg = flat(s.TRIGGER, t_ns, "", dict(
                k=k,
                d=int(dc.d),
                policy=dc.policy,
                certified=bool(dc.certified),
                d_largest=int(dc.d_largest),
                d_first=int(dc.d_first),
                ties=int(dc.ties),
                has_terms=tm is not None,
                terms_d=np.array(tm.d if tm else (), dtype=np.int64),
                l_q=_f64(tm.l_q if tm else None),
                l_s=_f64(tm.l_s if tm else None),
                l_p=_f64(tm.l_p if tm else None),
                ce_term=_f64(tm.ce_term if tm else None),
                rhs=_f64(tm.rhs if tm else None),
                margin=_f64(tm.margin if tm else None),
                holds=np.array(tm.holds if tm else (), dtype=bool),
            ))
            self._put(s.T_TRIGGER, msg, t_ns)
            if dc.certificate is not None:
                self._add_certificate(k, t_ns, int(dc.d), dc.certificate)
        if rec.triggered:
            msg = flat(s.COMPUTE, t_ns, "", dict(
                k=k,
                vta_ms=float(tk.ms) if tk else 0.0,
                vta_cpu_ms=float(tk.cpu_ms) if tk else 0.0,
                mpc_ms=float(pl.solve_ms) if pl else 0.0,
                mpc_cpu_ms=float(pl.cpu_ms) if pl else 0.0,
                encode_ms=enc_ms,
                decode_ms=float(rec.decode_ms),
            ))
            self._put(s.T_COMPUTE, msg, t_ns)

    def _add_certificate(self, k: int, t_ns: int, d: int, c: Certificate) -> None:
        msg = flat(s.CERTIFICATE, t_ns, "", dict(
            k=k, d=d, phase=c.phase, bound=c.bound, error_px=float(c.error_px),
            eps_trk=float(c.eps_trk), eps_hold=float(c.eps_hold), model=c.model,
            beta=_f64(c.beta), cf=_f64(c.cf), xi=_f64(c.xi), margin=_f64(c.margin),
            image_slack=_f64(c.image_slack)))
        self._put(s.T_CERTIFICATE, msg, t_ns)

    def finish(self) -> Path:
        """Write the summary, fsync, and rename ``.partial`` to the final path; returns it."""
        if self._closed:
            raise LogError(f"{self.path}: finish after finish/abort")
        self._closed = True
        try:
            self._mcap.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            if self.path.exists() and not self._force:
                raise LogError(f"{self.path}: exists, use --force (left {self.partial_path})")
            os.replace(self.partial_path, self.path)
            dfd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError as err:
            raise LogError(f"{self.path}: cannot finish: {err.strerror}") from err
        return self.path

    def abort(self) -> None:
        """Close the file without a summary, leaving ``path.partial`` (as a kill would)."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(OSError, ValueError):
            self._file.flush()
        self._file.close()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            if not self._closed:
                self.finish()
        else:
            self.abort()
