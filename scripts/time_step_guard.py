"""The cost of the training step guard (method/step_guard.py) against one stage-3 step on the
sample bag with the ddad6 config: `.venv/bin/python scripts/time_step_guard.py` (docs/reliability.md)."""

import time

from sesc_ros.calibrate import ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.trainer import Trainer


def main() -> None:
    cfg = load_config('config/ddad6.yaml', ['train.skip_stages=[monodepth,rotation,end_to_end,polish]'])
    ing = ingest_bag('bags/ddad6_sample', cfg, progress=False)
    tr = Trainer(ing.cfg, [c.name for c in ing.cfg.cameras], ing.samples[:20], prior=ing.cams.prior_extrinsics())
    for _ in range(3):  # warm-up
        tr.step()
    t = time.perf_counter()
    for _ in range(10):
        tr.step()
    step = (time.perf_counter() - t) / 10
    params = [p for g in tr.optimizer.param_groups for p in g['params']]
    guard = tr.guard
    t = time.perf_counter()
    for _ in range(50):
        guard.gradient_fault(params)
        guard.update_fault(params, tr.rig.translation.detach())
    checks = (time.perf_counter() - t) / 50
    t = time.perf_counter()
    for _ in range(10):
        guard._good_age = 10**6  # force the copy that good_step takes every GOOD_STATE_EVERY steps
        guard.good_step(tr.model, tr.optimizer)
    copy = (time.perf_counter() - t) / 10
    print(f'stage-3 step {step * 1e3:.0f} ms; checks {checks * 1e3:.2f} ms ({checks / step:.1%}); '
          f'state copy {copy * 1e3:.1f} ms every 10 steps ({copy / 10 / step:.2%})')


if __name__ == '__main__':
    main()
