"""A scene as a tree of posed nodes (what the renderer and the viewer share).

Every node has a position and an orientation relative to its parent; its world
pose is the product of the transforms along its chain from the root.
Re-parenting keeps the world pose by default. The tree is pure numpy: the
simulation drives it, and any number of readers (the web viewer, the camera
renderer) take poses from it. Nothing here imports a viewer.

Conventions: a pose maps child coordinates to parent coordinates,
``x_parent = R @ x_child + p``; quaternions are scalar-first ``(w, x, y, z)``
(viser's convention); lengths are metres. Paths look like ``/target/port``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np


def _vec3(name: str, a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite, got {a}")
    return a


def quat_to_matrix(wxyz) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion ``(w, x, y, z)`` (normalised here; must be non-zero)."""
    q = np.asarray(wxyz, dtype=np.float64)
    if q.shape != (4,):
        raise ValueError(f"quaternion must have shape (4,), got {q.shape}")
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"quaternion must be finite and non-zero, got {q}")
    w, x, y, z = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(rot) -> np.ndarray:
    """Quaternion ``(w, x, y, z)`` with w >= 0 of a rotation matrix (3, 3)."""
    m = np.asarray(rot, dtype=np.float64)
    if m.shape != (3, 3):
        raise ValueError(f"rotation must have shape (3, 3), got {m.shape}")
    # Shepperd's method: branch on the largest of the four squared components.
    tr = np.trace(m)
    diag = np.diag(m)
    k = int(np.argmax([tr, *diag]))
    if k == 0:
        s = 2.0 * np.sqrt(max(1.0 + tr, 0.0))
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    else:
        i = k - 1
        j, kk = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + m[i, i] - m[j, j] - m[kk, kk], 0.0))
        q = np.empty(4)
        q[0] = (m[kk, j] - m[j, kk]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + kk] = (m[kk, i] + m[i, kk]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def _orthonormal(name: str, rot) -> np.ndarray:
    m = np.asarray(rot, dtype=np.float64)
    if m.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3), got {m.shape}")
    if not np.allclose(m @ m.T, np.eye(3), atol=1e-6) or np.linalg.det(m) < 0:
        raise ValueError(f"{name} must be a proper rotation matrix")
    return m


@dataclass(frozen=True)
class Pose:
    """A rigid transform: ``x_parent = rotation @ x_child + position_m``."""

    position_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self):
        p = _vec3("position_m", self.position_m).copy()
        r = _orthonormal("rotation", self.rotation).copy()
        p.setflags(write=False)
        r.setflags(write=False)
        object.__setattr__(self, "position_m", p)
        object.__setattr__(self, "rotation", r)

    @classmethod
    def from_wxyz(cls, position_m, wxyz) -> Pose:
        return cls(position_m, quat_to_matrix(wxyz))

    @classmethod
    def from_matrix(cls, t) -> Pose:
        t = np.asarray(t, dtype=np.float64)
        if t.shape != (4, 4):
            raise ValueError(f"transform must have shape (4, 4), got {t.shape}")
        return cls(t[:3, 3], t[:3, :3])

    @property
    def wxyz(self) -> np.ndarray:
        return matrix_to_quat(self.rotation)

    def matrix(self) -> np.ndarray:
        """Homogeneous transform (4, 4)."""
        t = np.eye(4)
        t[:3, :3] = self.rotation
        t[:3, 3] = self.position_m
        return t

    def __matmul__(self, other: Pose) -> Pose:
        """``a @ b``: apply b, then a (b is expressed in a's frame)."""
        return Pose(self.rotation @ other.position_m + self.position_m, self.rotation @ other.rotation)

    def inverse(self) -> Pose:
        rt = self.rotation.T
        return Pose(-rt @ self.position_m, rt)

    def apply(self, points_m) -> np.ndarray:
        """Map points (n, 3) from this pose's child frame to its parent frame."""
        pts = np.asarray(points_m, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (n, 3), got {pts.shape}")
        return pts @ self.rotation.T + self.position_m

    def isclose(self, other: Pose, atol: float = 1e-9) -> bool:
        return bool(np.allclose(self.matrix(), other.matrix(), atol=atol))


def look_at(eye_m, target_m, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Rotation (3, 3) whose +x axis points from `eye_m` to `target_m`, +z as close to `up` as possible.

    The body convention of the inspector: +x is the boresight of its camera.
    """
    f = _vec3("target_m", target_m) - _vec3("eye_m", eye_m)
    n = np.linalg.norm(f)
    if n < 1e-12:
        return np.eye(3)
    f = f / n
    u = np.asarray(up, dtype=np.float64)
    side = np.cross(u, f)
    if np.linalg.norm(side) < 1e-9:  # looking along `up`: pick any perpendicular
        side = np.cross(np.array([0.0, 1.0, 0.0]) if abs(f[1]) < 0.9 else np.array([1.0, 0.0, 0.0]), f)
    y = side / np.linalg.norm(side)
    z = np.cross(f, y)
    return np.column_stack([f, y, z])


class SceneNode:
    """One node: a name, a parent, a pose relative to the parent, and free-form `meta`
    (what the node looks like: readers such as the viewer interpret it)."""

    __slots__ = ("name", "parent", "local", "children", "meta")

    def __init__(self, name: str, parent: SceneNode | None, local: Pose, meta: dict | None = None):
        self.name = name
        self.parent = parent
        self.local = local
        self.children: dict[str, SceneNode] = {}
        self.meta = dict(meta or {})

    @property
    def path(self) -> str:
        if self.parent is None:
            return "/"
        parent = self.parent.path
        return (parent if parent != "/" else "") + "/" + self.name

    def world(self) -> Pose:
        """World pose: the product of the local transforms from the root down to this node."""
        pose = self.local
        node = self.parent
        while node is not None:
            pose = node.local @ pose
            node = node.parent
        return pose

    def ancestors(self) -> Iterator[SceneNode]:
        node = self.parent
        while node is not None:
            yield node
            node = node.parent

    def __repr__(self) -> str:
        return f"SceneNode({self.path!r})"


def _split(path: str) -> list[str]:
    if not isinstance(path, str) or not path.startswith("/"):
        raise ValueError(f"scene paths are absolute, like '/target/port'; got {path!r}")
    return [s for s in path.split("/") if s]


class SceneTree:
    """A tree of `SceneNode`s under a fixed root ``/`` (the world frame).

    Readers poll cheaply: `revision` counts pose changes, `structure_revision`
    counts added, removed and re-parented nodes, and `drain_changed()` returns
    the paths whose local pose changed since the last drain.
    """

    def __init__(self):
        self.root = SceneNode("", None, Pose())
        self.revision = 0
        self.structure_revision = 0
        self._changed: set[str] = set()

    # ---- lookup
    def get(self, path: str) -> SceneNode:
        node = self.root
        for part in _split(path):
            try:
                node = node.children[part]
            except KeyError:
                raise KeyError(f"no scene node {path!r}") from None
        return node

    def __contains__(self, path: str) -> bool:
        try:
            self.get(path)
        except KeyError:
            return False
        return True

    def walk(self, start: str = "/") -> Iterator[SceneNode]:
        """Nodes depth-first, parents before children (the root excluded)."""
        stack = list(reversed(self.get(start).children.values()))
        while stack:
            node = stack.pop()
            yield node
            stack.extend(reversed(node.children.values()))

    # ---- structure
    def add(self, path: str, position_m=(0.0, 0.0, 0.0), rotation=None, *, wxyz=None, meta: dict | None = None) -> SceneNode:
        """Add a node at `path` (its parent must exist) with the given pose relative to the parent."""
        parts = _split(path)
        if not parts:
            raise ValueError("cannot add the root")
        parent = self.get("/" + "/".join(parts[:-1]))
        name = parts[-1]
        if name in parent.children:
            raise ValueError(f"scene node {path!r} already exists")
        node = SceneNode(name, parent, _pose(position_m, rotation, wxyz), meta)
        parent.children[name] = node
        self.structure_revision += 1
        return node

    def remove(self, path: str) -> None:
        node = self.get(path)
        if node.parent is None:
            raise ValueError("cannot remove the root")
        del node.parent.children[node.name]
        self.structure_revision += 1

    def reparent(self, path: str, new_parent: str, keep_world: bool = True) -> SceneNode:
        """Move the node at `path` (with its subtree) under `new_parent`.

        With ``keep_world=True`` its local pose becomes ``world(new_parent)^-1 @ world(node)``,
        so it and its descendants stay where they are in the world; otherwise the
        local pose is kept and the subtree moves with the new parent.
        Returns the node (its path changes).
        """
        node = self.get(path)
        parent = self.get(new_parent)
        if node.parent is None:
            raise ValueError("cannot re-parent the root")
        if parent is node or node in parent.ancestors():
            raise ValueError(f"cannot re-parent {path!r} under its own subtree {new_parent!r}")
        if node.name in parent.children and parent.children[node.name] is not node:
            raise ValueError(f"{new_parent!r} already has a child named {node.name!r}")
        if keep_world:
            node.local = parent.world().inverse() @ node.world()
        del node.parent.children[node.name]
        parent.children[node.name] = node
        node.parent = parent
        self.structure_revision += 1
        self.revision += 1
        self._changed.add(node.path)
        return node

    # ---- poses
    def set_pose(self, path: str, position_m=None, rotation=None, *, wxyz=None) -> None:
        """Set a node's pose relative to its parent; an omitted part keeps its value."""
        node = self.get(path)
        p = node.local.position_m if position_m is None else position_m
        r = node.local.rotation if rotation is None and wxyz is None else rotation
        node.local = _pose(p, r, wxyz)
        self.revision += 1
        self._changed.add(path)

    def world(self, path: str) -> Pose:
        return self.get(path).world()

    def drain_changed(self) -> set[str]:
        changed, self._changed = self._changed, set()
        return changed

    def to_dict(self) -> dict:
        """Every node's local and world pose, JSON-ready (lists of floats)."""
        out = {}
        for node in self.walk():
            w = node.world()
            out[node.path] = {
                "parent": node.parent.path,
                "position_m": node.local.position_m.tolist(),
                "wxyz": node.local.wxyz.tolist(),
                "world_position_m": w.position_m.tolist(),
                "world_wxyz": w.wxyz.tolist(),
            }
        return {"revision": self.revision, "nodes": out}


def _pose(position_m, rotation, wxyz) -> Pose:
    if rotation is not None and wxyz is not None:
        raise ValueError("give either rotation or wxyz, not both")
    if wxyz is not None:
        return Pose.from_wxyz(position_m, wxyz)
    return Pose(position_m, np.eye(3) if rotation is None else rotation)


# ---------------------------------------------------------------------------
# The proxops rendezvous scene: what the simulation drives each step.
# World = the target's LVLH frame (x radial / R-bar, y along-track / V-bar,
# z orbit normal). Node `meta` says what a node looks like, in SI, so that the
# web viewer and the camera renderer draw the same thing.

IN_M = 0.0254

RPO_NODES = ("/target", "/target/port", "/inspector", "/inspector/body", "/inspector/camera", "/estimate")


def rpo_scene(port_lvlh_m) -> SceneTree:
    """Build the rendezvous scene: target (with its docking port), inspector (body + camera), estimate.

    The target's geometry (body, port plate, markers) is the shared target model
    (`proxops.scene.target`), drawn in the /target frame by each reader.

    Parameters
    ----------
    port_lvlh_m : (3,) docking port target point in the target's LVLH frame, m.
    """
    port = _vec3("port_lvlh_m", port_lvlh_m)
    axis = int(np.argmax(np.abs(port)))
    # The port frame's +x is the face normal (along the port's dominant axis, outwards).
    normal = np.zeros(3)
    normal[axis] = np.sign(port[axis]) or 1.0
    port_rot = look_at(np.zeros(3), normal, up=(0.0, 0.0, 1.0) if axis != 2 else (1.0, 0.0, 0.0))
    tree = SceneTree()
    tree.add("/target", meta={"shape": "target_model", "label": "Target"})
    tree.add("/target/port", port, port_rot, meta={"shape": "port", "label": "Docking port"})
    tree.add("/inspector", meta={"label": "Inspector"})
    # The inspector node is its docking probe tip (the simulated point); its body sits
    # behind the tip, opposite the boresight (+x), so a docked inspector does not overlap the target.
    tree.add("/inspector/body", (-1.5 * IN_M, 0.0, 0.0), meta={"shape": "box", "size_m": [2 * IN_M] * 3, "color": [45, 110, 200]})
    tree.add("/inspector/camera", meta={"shape": "camera", "fov_rad": float(np.deg2rad(40.0)), "aspect": 4 / 3})
    tree.add("/estimate", meta={"shape": "marker", "radius_m": 0.25 * IN_M, "color": [220, 40, 60]})
    return tree


def drive_rpo(tree: SceneTree, r_lvlh_m, est_r_lvlh_m=None) -> None:
    """Set the scene from one trial's state at one step.

    Parameters
    ----------
    r_lvlh_m : (3,) truth position of the inspector (its probe tip), m, target LVLH.
    est_r_lvlh_m : (3,) or None, the navigation estimate of that position, m.

    The inspector points its boresight (+x) at the docking port (the model has
    no attitude dynamics); the target holds its LVLH attitude.
    """
    r = _vec3("r_lvlh_m", r_lvlh_m)
    port_world = tree.world("/target/port").position_m
    tree.set_pose("/inspector", r, look_at(r, port_world))
    if est_r_lvlh_m is not None:
        tree.set_pose("/estimate", _vec3("est_r_lvlh_m", est_r_lvlh_m))
