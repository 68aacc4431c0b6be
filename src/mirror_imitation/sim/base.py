"""What every body backend shares: closing itself on ``with`` and on garbage collection."""

from __future__ import annotations

from typing import TypeVar

_B = TypeVar("_B", bound="ClosesItself")


class ClosesItself:
    """A mixin for backends: ``with Backend(...) as body:`` closes it, and so does garbage collection."""

    def close(self) -> None:
        """Release the backend's resources (idempotent)."""
        raise NotImplementedError

    def __enter__(self: _B) -> _B:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
