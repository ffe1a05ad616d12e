"""The store's error types that every store module raises (kept apart to avoid cycles)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


class StoreError(Exception):
    """A store that cannot be opened or used as asked; ``str()`` is one line."""


class ObjectStoreError(StoreError):
    """An object store that cannot be reached or used: one line naming the URL.

    An unreachable endpoint, a missing bucket, refused credentials. It carries
    ``stop_execution = True`` like :class:`~fddflight.store.integrity.DiskFull`: a
    worker that cannot write to the store stops the whole execution at once instead
    of recording its run as failed (no run can finish then).
    """

    stop_execution = True

    def __init__(self, url: str, why: str):
        self.url = str(url)
        self.why = why
        super().__init__(f"{url}: {why}")

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.url, self.why))


class ScenarioMismatch(StoreError):
    """The store holds results of another scenario (a different scenario hash)."""


class CorruptStore(StoreError):
    """Runs whose record or trace is damaged; one line naming the first of them."""

    def __init__(self, root: Path | str, bad: list[Any]):
        self.bad = list(bad)
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        super().__init__(
            f"{root}: {bad[0].describe()}{more}; rerun `fddflight campaign run` to "
            "re-simulate (`fddflight campaign verify` lists them all)"
        )
        self.root = str(root)

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.root, self.bad))


__all__ = ["CorruptStore", "ObjectStoreError", "ScenarioMismatch", "StoreError"]
