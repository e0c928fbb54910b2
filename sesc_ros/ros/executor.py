"""How the calibrator node is spun: one single-threaded executor, in the foreground or on a thread."""

from __future__ import annotations

import threading

import rclpy
from rclpy.executors import SingleThreadedExecutor


def make_executor(context=None) -> SingleThreadedExecutor:
    """The node's executor: single-threaded on purpose.

    Callbacks only decode and enqueue (about 1 ms each) and training has its own thread; rclpy's
    MultiThreadedExecutor spends about twice the callbacks' own time in Python bookkeeping, which
    on 2 cores lost half the images of 6 cameras at 30 Hz (`sesc bench load`, docs/benchmarks.md).
    """
    return SingleThreadedExecutor(context=context)


def spin_in_thread(node, context) -> tuple[threading.Thread, SingleThreadedExecutor]:
    """Spin ``node`` on its own executor thread (tests and embedding)."""
    executor = make_executor(context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    return thread, executor


def stop_spinning(node, executor, context, thread: threading.Thread) -> None:
    """Tear down what :func:`spin_in_thread` started: trainer, executor, thread, node, context. The
    thread ends before the node goes: a spin still adding the node's waitables to its wait set
    raised InvalidHandle on a destroyed one (a warning in test_tf's teardown)."""
    node.shutdown()
    executor.shutdown()
    thread.join(10)
    node.destroy_node()
    rclpy.shutdown(context=context)
