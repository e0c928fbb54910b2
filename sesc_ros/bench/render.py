"""`sesc bench render`: simulator render throughput."""

from __future__ import annotations

import time


def bench_render(frames: int = 12) -> dict:
    """Render throughput of one camera of the ddad6 preset at the demo and the paper resolution."""
    from ..sim.render import Renderer
    from ..sim.rigs import ddad6
    from ..sim.trajectory import make_trajectory
    from ..sim.world import build_world

    traj = make_trajectory('urban', 20.0, seed=0)
    renderer = Renderer(build_world(traj, seed=0))
    out = {}
    for w, h in ((160, 96), (640, 384)):
        cam = ddad6(w, h).cameras[1]
        renderer.render(cam, traj.pose(1.0) @ cam.T_base_cam)  # warm-up
        t0 = time.perf_counter()
        for i in range(frames):
            renderer.render(cam, traj.pose(1.0 + 0.1 * i) @ cam.T_base_cam)
        fps = frames / (time.perf_counter() - t0)
        out[f'{w}x{h}'] = round(fps, 2)
        print(f'render {w}x{h} (2x2 supersampled + depth): {fps:.2f} images/s on one process')
    return out
