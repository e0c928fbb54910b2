"""A static transform tree from tf2 messages (a bag's /tf_static or the live topic) and walks up it."""

from __future__ import annotations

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
