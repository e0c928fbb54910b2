"""`sesc bench ingest`: the full ingest pipeline's rate against a plain rosbags read."""

from __future__ import annotations

import json
import time

from ..calibrate import ingest_bag
from ..config import Config
from ..ingest.bag_source import open_bag


def bench_ingest(bag: str, cfg: Config) -> dict:
    """Frames/s of the full ingest (decode + resize + sync + triplets) against a plain rosbags read."""
    t0 = time.perf_counter()
    n = 0
    with open_bag(bag) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n += 1
    plain = time.perf_counter() - t0
    ing = ingest_bag(bag, cfg, progress=False)
    images = sum(ing.stats.images.values())
    out = {'messages': n, 'images': images, 'plain_read_s': round(plain, 3), 'ingest_s': round(ing.seconds, 3),
           'ingest_images_per_s': round(images / ing.seconds, 1), 'plain_images_per_s': round(images / plain, 1),
           'ratio_ingest_over_plain_time': round(ing.seconds / plain, 2)}
    print(json.dumps(out, indent=2))
    return out
