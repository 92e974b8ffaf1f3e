"""The loop's messages as Foxglove's well-known protobuf schemas, so Foxglove
or Lichtblick draw a run without a plugin: the camera image, annotations over
it (robots, parts, goal, light), a 3-D scene in the table frame, the camera
calibration and a log line per event.

All positions are table metres (frame ``table``) or image pixels; times are
nanoseconds since the Unix epoch where the loop's clock is wall time, or
arena seconds otherwise.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CircleAnnotation_pb2 import CircleAnnotation
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TextAnnotation_pb2 import TextAnnotation
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

from arena.shapes import outline_on_table

FRAME_TABLE = "table"
FRAME_CAMERA = "camera"
ROBOT_DIAMETER = 0.033
ROBOT_HEIGHT = 0.034

ROBOT = Color(r=0.0, g=0.8, b=0.9, a=1.0)
PART = Color(r=0.25, g=0.8, b=0.25, a=1.0)
GOAL = Color(r=0.85, g=0.25, b=0.8, a=1.0)
LIGHT = Color(r=1.0, g=0.85, b=0.0, a=1.0)
WHITE = Color(r=1.0, g=1.0, b=1.0, a=1.0)
CLEAR = Color(r=0.0, g=0.0, b=0.0, a=0.0)

LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


def stamp(t: float) -> Timestamp:
    """Seconds -> protobuf Timestamp."""
    return stamp_ns(int(round(t * 1e9)))


def stamp_ns(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def seconds(ts: Timestamp) -> float:
    """Protobuf Timestamp -> seconds, as the recorder handed them to the tracker."""
    return (ts.seconds * 1_000_000_000 + ts.nanos) / 1e9


def raw_image(image: np.ndarray, t: float | Timestamp) -> RawImage:
    if image.ndim == 2:
        enc, step = "mono8", image.shape[1]
    else:
        enc, step = "bgr8", image.shape[1] * 3
    return RawImage(timestamp=t if isinstance(t, Timestamp) else stamp(t), frame_id=FRAME_CAMERA, width=image.shape[1], height=image.shape[0],
                    encoding=enc, step=step, data=np.ascontiguousarray(image).tobytes())


def compressed_image(data: bytes, t: float | Timestamp, fmt: str = "jpeg") -> CompressedImage:
    return CompressedImage(timestamp=t if isinstance(t, Timestamp) else stamp(t), frame_id=FRAME_CAMERA, data=data, format=fmt)


def camera_calibration(camera, t: float) -> CameraCalibration:
    """The camera's intrinsics and distortion (plumb_bob: k1 k2 p1 p2 k3)."""
    K = np.asarray(camera.K, float)
    P = np.zeros((3, 4))
    P[:, :3] = K
    d = list(np.asarray(camera.dist, float).reshape(-1)[:5]) + [0.0] * max(0, 5 - len(camera.dist))
    model = "plumb_bob"
    # Foxglove's names for OpenCV's rational and fisheye lenses.
    if getattr(camera, "lens", "pinhole") == "fisheye":
        model, d = "kannala_brandt", list(np.asarray(camera.dist, float).reshape(-1)[:4])
    elif getattr(camera, "lens", "pinhole") == "rational":
        model, d = "rational_polynomial", list(np.asarray(camera.dist, float).reshape(-1)[:8])
    return CameraCalibration(timestamp=stamp(t), frame_id=FRAME_CAMERA, width=int(camera.width),
                             height=int(camera.height), distortion_model=model, D=d,
                             K=list(K.reshape(-1)), R=list(np.eye(3).reshape(-1)), P=list(P.reshape(-1)))


def log(t: float, kind: str, text: str, level: str = "info") -> Log:
    return Log(timestamp=stamp(t), level=LOG_LEVELS.get(level, 2), message=f"{kind}: {text}" if text else kind,
               name="kbarena")


def _pose(x=0.0, y=0.0, z=0.0, yaw=0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z),
                orientation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))


def _outline(part_cfg, pose) -> np.ndarray:
    return np.asarray(outline_on_table(part_cfg, np.asarray(pose, float)), float).reshape(-1, 2)


class _Tiled:
    """Many copies of one message in a repeated field, differing only in two
    doubles (a position's x and y), built as protobuf wire bytes with numpy:
    one message is made and serialized with marker values, its bytes tiled
    once per item and the markers overwritten; the parent parses them all in
    one call (``MergeFromString``). The same bytes the messages made one by
    one would serialize to, without a Python step per robot.

    Parameters
    ----------
    parent : message
        An empty message of the parent type (its serialization is the prefix).
    field : str
        The repeated field.
    make : callable(x, y) -> message
        The item at (x, y).
    """

    _X, _Y = 1234.5678901234, -8765.4321098765

    def __init__(self, parent, field: str, make):
        one = type(parent)()
        getattr(one, field).append(make(self._X, self._Y))
        blob = one.SerializeToString()
        ox, oy = blob.find(np.float64(self._X).tobytes()), blob.find(np.float64(self._Y).tobytes())
        if ox < 0 or oy < 0 or blob.count(np.float64(self._X).tobytes()) != 1:
            raise ValueError(f"cannot tile {type(parent).__name__}.{field}")
        self.blob = np.frombuffer(blob, np.uint8)
        self.ox, self.oy = ox, oy

    def bytes(self, xy) -> bytes:
        xy = np.asarray(xy, "<f8").reshape(-1, 2)
        n = len(xy)
        a = np.tile(self.blob, (n, 1))
        a[:, self.ox:self.ox + 8] = np.ascontiguousarray(xy[:, 0]).view(np.uint8).reshape(n, 8)
        a[:, self.oy:self.oy + 8] = np.ascontiguousarray(xy[:, 1]).view(np.uint8).reshape(n, 8)
        return a.tobytes()


def _robot_cylinder(x, y) -> CylinderPrimitive:
    return CylinderPrimitive(pose=_pose(float(x), float(y), ROBOT_HEIGHT / 2),
                             size=Vector3(x=ROBOT_DIAMETER, y=ROBOT_DIAMETER, z=ROBOT_HEIGHT),
                             bottom_scale=1.0, top_scale=1.0, color=ROBOT)


class Annotator:
    """Builds the scene and image annotations of one step from the arena
    config (part shapes, goal) and the camera model (table -> pixels)."""

    def __init__(self, cfg, camera=None):
        self.cfg = cfg
        self.camera = camera
        self.parts = {p.id: p for p in cfg.parts}
        g = cfg.goal
        self.goal = (g.part, np.array([g.x, g.y, g.theta])) if g.part in self.parts else None
        self._cylinders = _Tiled(SceneEntity(), "cylinders", _robot_cylinder)

    # -- 3-D, table frame ------------------------------------------------------
    def scene(self, t: float, state, command=None) -> SceneUpdate:
        ts = stamp(t)
        ents = []
        if state is not None and state.n_robots:
            robots = SceneEntity(timestamp=ts, frame_id=FRAME_TABLE, id="robots")
            robots.MergeFromString(self._cylinders.bytes(state.robot_xy))
            ents.append(robots)
        if state is not None:
            lines = [self._loop3(_outline(self.parts[p.id], p.pose), PART, 0.004)
                     for p in state.parts if p.id in self.parts]
            if lines:
                ents.append(SceneEntity(timestamp=ts, frame_id=FRAME_TABLE, id="parts", lines=lines))
            if state.light is not None and state.light.radius > 0:
                d = 2 * state.light.radius
                ents.append(SceneEntity(timestamp=ts, frame_id=FRAME_TABLE, id="light", cylinders=[
                    CylinderPrimitive(pose=_pose(state.light.x, state.light.y, 0.0005),
                                      size=Vector3(x=d, y=d, z=0.001), bottom_scale=1.0, top_scale=1.0,
                                      color=Color(r=1.0, g=0.85, b=0.0, a=0.25 + 0.35 * state.light.intensity))]))
        if self.goal is not None:
            pid, pose = self.goal
            ents.append(SceneEntity(timestamp=ts, frame_id=FRAME_TABLE, id="goal",
                                    lines=[self._loop3(_outline(self.parts[pid], pose), GOAL, 0.003)]))
        if command is not None:
            r = max(float(command.radius), 0.005)
            circle = np.c_[command.x + r * np.cos(np.linspace(0, 2 * np.pi, 33)[:-1]),
                           command.y + r * np.sin(np.linspace(0, 2 * np.pi, 33)[:-1])]
            ents.append(SceneEntity(timestamp=ts, frame_id=FRAME_TABLE, id="light_command",
                                    lines=[self._loop3(circle, LIGHT, 0.002)]))
        return SceneUpdate(entities=ents)

    @staticmethod
    def _loop3(xy, color, thickness) -> LinePrimitive:
        return LinePrimitive(type=LinePrimitive.Type.LINE_LOOP, pose=_pose(), thickness=thickness,
                             scale_invariant=False, color=color,
                             points=[Point3(x=float(x), y=float(y), z=0.001) for x, y in xy])

    # -- over the image ---------------------------------------------------------
    def image(self, t: float, state, command=None, text: str = "") -> ImageAnnotations:
        ts = stamp(t)
        out = ImageAnnotations()
        cam = self.camera
        if cam is None:
            return out
        if state is not None and state.n_robots:
            px = cam.project(np.c_[state.robot_xy, np.full(state.n_robots, ROBOT_HEIGHT)])
            rpx = self._radius_px(ROBOT_DIAMETER / 2)
            # Every circle carries the step's stamp: one made with it, tiled.
            circles = _Tiled(out, "circles", lambda u, v: CircleAnnotation(
                timestamp=ts, position=Point2(x=u, y=v), diameter=2 * rpx, thickness=2.0, fill_color=CLEAR,
                outline_color=ROBOT))
            out.MergeFromString(circles.bytes(px))
        if state is not None:
            for p in state.parts:
                if p.id in self.parts:
                    out.points.append(self._loop2(_outline(self.parts[p.id], p.pose), PART, ts))
            if state.light is not None and state.light.radius > 0:
                c = cam.project([[state.light.x, state.light.y, 0.0]])[0]
                out.circles.append(CircleAnnotation(timestamp=ts, position=Point2(x=float(c[0]), y=float(c[1])),
                                                    diameter=2 * self._radius_px(state.light.radius),
                                                    thickness=2.0, fill_color=CLEAR, outline_color=LIGHT))
        if self.goal is not None:
            pid, pose = self.goal
            out.points.append(self._loop2(_outline(self.parts[pid], pose), GOAL, ts))
        if command is not None:
            c = cam.project([[command.x, command.y, 0.0]])[0]
            s = 12.0
            out.points.append(PointsAnnotation(
                timestamp=ts, type=PointsAnnotation.Type.LINE_LIST, thickness=2.0, outline_color=LIGHT,
                points=[Point2(x=float(c[0] - s), y=float(c[1])), Point2(x=float(c[0] + s), y=float(c[1])),
                        Point2(x=float(c[0]), y=float(c[1] - s)), Point2(x=float(c[0]), y=float(c[1] + s))]))
        if text:
            out.texts.append(TextAnnotation(timestamp=ts, position=Point2(x=10.0, y=30.0), text=text,
                                            font_size=24.0, text_color=WHITE,
                                            background_color=Color(r=0.0, g=0.0, b=0.0, a=0.6)))
        return out

    def _radius_px(self, r: float) -> float:
        cam = self.camera
        a = cam.project([[0.0, 0.0, 0.0], [r, 0.0, 0.0]])
        return float(np.hypot(*(a[1] - a[0])))

    def _loop2(self, xy, color, ts) -> PointsAnnotation:
        px = self.camera.project(np.c_[xy, np.zeros(len(xy))])
        return PointsAnnotation(timestamp=ts, type=PointsAnnotation.Type.LINE_LOOP, thickness=2.0,
                                outline_color=color, points=[Point2(x=float(u), y=float(v)) for u, v in px])


def encode_jpeg(image: np.ndarray, quality: int = 90) -> bytes:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def decode_image(msg) -> np.ndarray:
    """A RawImage or CompressedImage back to the BGR (or grey) array (also the
    classes a reader builds from the file's own schema)."""
    if msg.DESCRIPTOR.full_name == "foxglove.RawImage":
        ch = 1 if msg.encoding == "mono8" else 3
        a = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.step)[:, :msg.width * ch]
        return a.reshape(msg.height, msg.width, ch) if ch == 3 else a.reshape(msg.height, msg.width)
    from .frames import decode_jpeg  # the live side's decoder: replay sees the same pixels

    img = decode_jpeg(msg.data)
    if img is None:
        raise ValueError(f"undecodable {msg.format} image")
    return img
