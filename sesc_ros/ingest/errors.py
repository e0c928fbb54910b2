"""The ingest package's error type: every input that cannot be used raises a subclass of it."""


class IngestError(Exception):
    """Input (a bag, a message) that cannot be used; the message says why."""


class BagError(IngestError, RuntimeError):
    """A bag that cannot be used as configured; the message says why and what the bag holds."""


class DecodeError(IngestError, ValueError):
    """A message that cannot be turned into an image / intrinsics / speed; ``reason`` is the
    drop-count key (see ingest.pipeline.DROP_REASONS)."""

    def __init__(self, message: str, reason: str = 'decode') -> None:
        super().__init__(message)
        self.reason = reason
