"""`with thing:` for everything the bench opens and must close: links, captures, databases."""

from __future__ import annotations

from types import TracebackType
from typing import Self


class Closing:
    """A mixin: the object is its own context manager, and leaving the block closes it."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
