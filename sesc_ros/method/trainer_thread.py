"""The trainer on a background thread (the live node): calls between steps, errors kept, clean stop."""

from __future__ import annotations

import concurrent.futures
import queue
import threading
from collections.abc import Callable

from .trainer import Trainer


class TrainerThread:
    """Runs a trainer in the background; exceptions are kept for diagnostics, never raised."""

    def __init__(self, trainer: Trainer, min_samples: int = 1, idle_s: float = 0.2, refine_steps: int = 0) -> None:
        self.trainer, self.min_samples, self.idle_s = trainer, min_samples, idle_s
        self.refine_steps = refine_steps  # > 0: keep refining in the last stage after the curriculum
        self.stop_event = threading.Event()
        self.error: str | None = None
        self._calls: queue.Queue[tuple[Callable[[], object], concurrent.futures.Future]] = queue.Queue()
        self._thread = threading.Thread(target=self._loop, name='sesc-trainer', daemon=True)

    def start(self) -> None:
        self._thread.start()

    def call(self, fn: Callable[[], object]) -> concurrent.futures.Future:
        """Run ``fn`` on the trainer thread between two steps (e.g. a checkpoint that must not see
        a half-applied optimiser step); the future holds its result or exception."""
        future: concurrent.futures.Future = concurrent.futures.Future()
        if not self._thread.is_alive():
            future.set_exception(RuntimeError('trainer thread is not running'))
            return future
        self._calls.put((fn, future))
        return future

    def _run_calls(self) -> None:
        while True:
            try:
                fn, future = self._calls.get_nowait()
            except queue.Empty:
                return
            try:
                future.set_result(fn())
            except Exception as exc:  # handed to the caller
                future.set_exception(exc)

    def _loop(self) -> None:
        while not self.stop_event.is_set():
            self._run_calls()
            if self.trainer.finished and self.refine_steps > 0:
                self.trainer.continue_refining(self.refine_steps)
            if self.trainer.finished or len(self.trainer.source) < self.min_samples:
                self.stop_event.wait(self.idle_s)
                continue
            try:
                self.trainer.step()
            except Exception as exc:  # reported on diagnostics; the node stays up
                self.error = f'{type(exc).__name__}: {exc}'
                self.stop_event.wait(self.idle_s * 10)

    def stop(self, timeout: float = 30.0) -> None:
        self.stop_event.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        self._run_calls()  # nothing waits forever on a call queued as the thread stopped

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()
