"""A static transform tree from tf2 messages (a bag's /tf_static or the live topic) and what the
rig's mounting is in it. One implementation for the bag path and the live node."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..transforms import matrix_from_quaternion, transform

Edges = dict[str, tuple[str, np.ndarray]]  # child frame -> (parent frame, T_parent_child)


def add_transforms(edges: Edges, transforms) -> None:
    """Add geometry_msgs/TransformStamped messages (any message object with the ROS fields)."""
    for tf in transforms:
        q = tf.transform.rotation
        t = tf.transform.translation
        edges[tf.child_frame_id] = (tf.header.frame_id, transform(matrix_from_quaternion([q.x, q.y, q.z, q.w]),
                                                                  np.array([t.x, t.y, t.z])))


def frame_in_root(edges: Edges, frame: str) -> tuple[str, np.ndarray] | None:
    """(root frame, T_root_frame) by walking the static tree up from ``frame``."""
    T = np.eye(4)
    cur, hops = frame, 0
    if frame not in edges:
        return None
    while cur in edges and hops < 64:
        parent, T_pc = edges[cur]
        T = T_pc @ T
        cur, hops = parent, hops + 1
    return cur, T


@dataclass
class Mounting:
    """Where the cameras sit in one static tree: the pose of each in the common root frame."""

    T_root_cam: dict[str, np.ndarray] = field(default_factory=dict)  # camera name -> T_root_cam
    root: str = ''
    missing: list[str] = field(default_factory=list)  # cameras whose frame the tree lacks

    @property
    def complete(self) -> bool:
        return not self.missing and bool(self.T_root_cam)

    def extrinsics(self, reference: str) -> dict[str, np.ndarray]:
        """T_cam_from_ref of every mounted camera (empty when the reference is not mounted)."""
        if reference not in self.T_root_cam:
            return {}
        T_ref = self.T_root_cam[reference]
        return {n: np.linalg.inv(T) @ T_ref for n, T in self.T_root_cam.items()}


def camera_mounting(edges: Edges, frames: dict[str, str]) -> Mounting:
    """The cameras (name -> frame id) in the tree. Cameras in disconnected trees give no usable
    relative pose, so then nothing is mounted and all are missing."""
    found = {n: frame_in_root(edges, f) for n, f in frames.items()}
    roots = {r[0] for r in found.values() if r}
    if len(roots) != 1:
        return Mounting(missing=list(frames))
    return Mounting({n: r[1] for n, r in found.items() if r}, roots.pop(), [n for n, r in found.items() if not r])


def positions_in_frame(edges: Edges, mounting: Mounting, frame: str) -> dict[str, np.ndarray] | None:
    """Each mounted camera's position in ``frame`` (e.g. the odometry's child frame), or None when
    ``frame`` is not in the cameras' tree."""
    found = (mounting.root, np.eye(4)) if frame == mounting.root else frame_in_root(edges, frame)
    if found is None or found[0] != mounting.root:
        return None
    T_frame_root = np.linalg.inv(found[1])
    return {n: (T_frame_root @ T)[:3, 3] for n, T in mounting.T_root_cam.items()}
