"""Assembly plans: the parts, where they start, and the oriented waypoints
that bring each of them to its place, in the order they are to be reached.

A plan is a TOML file (shipped ones live in ``deploy/plans/``)::

    name = "two-squares"
    pusher = "hand"            # or "learned"; the command line may override
    time_limit = 1800          # s of arena time for the whole plan
    swarm_x = -0.35            # where the swarm and the light start (m)
    swarm_y = -0.3

    [[parts]]                  # the keys of an arena config's [[parts]]
    id = 0
    shape = "square"
    size = 0.15
    x = -0.2
    y = 0.0
    theta_deg = 0
    marker = 0

    [[waypoints]]              # reached in this order
    part = 0
    x = 0.1
    y = 0.0
    theta_deg = 0
    position_tolerance = 0.02  # m
    angle_tolerance_deg = 8

A part's last waypoint is where it belongs in the assembled object; its
earlier ones are via points on the way there. A via point counts as reached
once the part is within its tolerances of it, or has gone past it towards
the part's next waypoint and lies within them of that way on, its heading in
(a part carried past a via point is turned where it is, not pushed back).

Loading checks that every waypoint names a known part, that each part fits
on the table at each of its waypoints, and that no two parts overlap in the
final layout (touching is what assembling means; overlapping is an
impossible plan). Errors are one line naming the file and the key.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arena.config import PartConfig, Section, TableConfig, config_from_dict
from arena.errors import ConfigError
from arena.geometry import se2_apply
from arena.shapes import part_pieces

PUSHERS = ("hand", "learned")
# Two parts whose pieces interpenetrate by more than this (m) overlap;
# anything less is contact (parts pressed together, rounding in the file).
OVERLAP_SLACK = 0.002


@dataclass(frozen=True)
class Waypoint:
    """One oriented waypoint of one part (table frame; m, rad)."""
    part: int
    x: float
    y: float
    theta: float
    position_tolerance: float = 0.02
    angle_tolerance: float = math.radians(8.0)

    @property
    def pose(self) -> np.ndarray:
        return np.array([self.x, self.y, self.theta])


@dataclass(frozen=True)
class AssemblyPlan:
    name: str
    parts: tuple[PartConfig, ...]
    waypoints: tuple[Waypoint, ...]
    pusher: str = "hand"
    time_limit: float = 3600.0
    # Where the swarm (and the light) start (table m).
    swarm_xy: tuple[float, float] = (-0.35, -0.3)
    file: str | None = None

    def part(self, part_id: int) -> PartConfig:
        return next(p for p in self.parts if p.id == part_id)

    def final_waypoints(self) -> dict[int, Waypoint]:
        """Each part's last waypoint: its place in the assembled object."""
        out: dict[int, Waypoint] = {}
        for w in self.waypoints:
            out[w.part] = w
        return out

    def final_poses(self) -> dict[int, np.ndarray]:
        """Pose of every part once the plan is done (start pose if it has no waypoint)."""
        last = self.final_waypoints()
        return {p.id: (last[p.id].pose if p.id in last else np.array([p.x, p.y, p.theta])) for p in self.parts}


def load_plan(path: str | Path, table: TableConfig | None = None) -> AssemblyPlan:
    """Read and validate a plan file against ``table`` (the default table if None).

    Raises
    ------
    ConfigError
        One line naming the file, the key and what is wrong.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(str(path), None, "no such plan file") from None
    except OSError as e:
        raise ConfigError(str(path), None, f"cannot read ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(path), None, f"not valid TOML: {e}") from None
    return plan_from_dict(data, str(path), table)


def plan_from_dict(data: dict, file: str | None = None, table: TableConfig | None = None) -> AssemblyPlan:
    table = table or TableConfig()
    root = Section(data, file)
    name = root.str("name", Path(file).stem if file else "plan")
    pusher = root.choice("pusher", PUSHERS, "hand")
    time_limit = root.float("time_limit", 3600.0, min=1.0)
    swarm = (root.float("swarm_x", -0.35), root.float("swarm_y", -0.3))
    # Parts read exactly as an arena config reads them, errors included.
    parts_raw = data.get("parts")
    if not parts_raw:
        raise root.error("parts", "a plan needs at least one [[parts]] table")
    if not isinstance(parts_raw, list) or not all(isinstance(x, dict) for x in parts_raw):
        raise root.error("parts", "must be an array of tables ([[parts]])")
    first = parts_raw[0].get("id", 0)
    parts = config_from_dict({"parts": parts_raw, "goal": {"part": first if isinstance(first, int) else 0}},
                             file).parts
    root.subs("parts")
    ids = {p.id: p for p in parts}
    waypoints = []
    for s in root.subs("waypoints"):
        pid = s.int("part", min=0)
        if pid not in ids:
            raise s.error("part", f"unknown part {pid}; the plan's parts are {sorted(ids)}")
        w = Waypoint(pid, s.float("x"), s.float("y"), math.radians(s.float("theta_deg", 0.0)),
                     s.float("position_tolerance", 0.02, min=0.001, max=0.5),
                     math.radians(s.float("angle_tolerance_deg", 8.0, min=0.1, max=180.0)))
        s.finish()
        off = _off_table(ids[pid], w.pose, table)
        if off is not None:
            raise s.error("x", f"part {pid} at ({w.x:g}, {w.y:g}, {math.degrees(w.theta):g} deg) leaves "
                               f"the {table.width:g} x {table.height:g} m table by {off * 1000:.0f} mm")
        waypoints.append(w)
    if not waypoints:
        raise root.error("waypoints", "a plan needs at least one [[waypoints]] table")
    root.finish()
    plan = AssemblyPlan(name, parts, tuple(waypoints), pusher, time_limit, swarm, file)
    for p in parts:
        off = _off_table(p, np.array([p.x, p.y, p.theta]), table)
        if off is not None:
            raise ConfigError(file, f"parts[{parts.index(p)}].x",
                              f"part {p.id} starts off the table by {off * 1000:.0f} mm")
    clash = final_overlap(plan)
    if clash is not None:
        a, b, depth = clash
        raise ConfigError(file, "waypoints", f"parts {a} and {b} overlap by {depth * 1000:.0f} mm "
                                             f"in the final layout")
    return plan


def pieces_at(part: PartConfig, pose) -> list[np.ndarray]:
    """The part's convex pieces at ``pose`` (x, y, theta), table frame."""
    return [se2_apply(np.asarray(pose, float), q) for q in part_pieces(part)]


def _off_table(part: PartConfig, pose, table: TableConfig) -> float | None:
    pts = np.concatenate(pieces_at(part, pose))
    over = max(float(np.max(np.abs(pts[:, 0]))) - table.width / 2, float(np.max(np.abs(pts[:, 1]))) - table.height / 2)
    return over if over > 1e-6 else None


def penetration(a: np.ndarray, b: np.ndarray) -> float:
    """How deep two convex polygons (K, 2) interpenetrate (m); <= 0 when apart.

    Separating-axis test: the smallest overlap of the two projections over
    every edge normal of either polygon."""
    depth = math.inf
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], 1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        pa, pb = a @ normals.T, b @ normals.T
        overlap = np.minimum(pa.max(0), pb.max(0)) - np.maximum(pa.min(0), pb.min(0))
        depth = min(depth, float(overlap.min()))
    return depth


def final_overlap(plan: AssemblyPlan) -> tuple[int, int, float] | None:
    """The first pair of parts that overlap in the final layout, with the depth."""
    poses = plan.final_poses()
    geo = {p.id: pieces_at(p, poses[p.id]) for p in plan.parts}
    ids = [p.id for p in plan.parts]
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            d = max(penetration(pa, pb) for pa in geo[a] for pb in geo[b])
            if d > OVERLAP_SLACK:
                return a, b, d
    return None
