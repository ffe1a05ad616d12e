"""Checks a command makes before it creates anything: is the Dask scheduler there?

:func:`check_scheduler` parses a ``--scheduler`` address and opens a TCP connection
to it (a few seconds at most), so an unreachable or malformed address is refused with
one line before a results folder is created. The folder itself is checked by
:func:`fddflight.store.check_out_dir`.
"""

from __future__ import annotations

import socket

from fddflight.execution.executor import ExecutorError

__all__ = ["check_scheduler"]

#: schemes whose address is ``host:port`` and can be probed with a TCP connection
_TCP_SCHEMES = ("tcp", "tls", "ws", "wss")


def check_scheduler(address: str | None, *, timeout_s: float = 5.0) -> None:
    """Refuse a ``--scheduler`` address that is malformed or where nothing listens.

    ``None`` (local processes) and ``"local"`` (a Dask cluster started here) pass.

    Raises
    ------
    ExecutorError
        One line naming the address and what is wrong with it.
    """
    if address is None or address == "local":
        return
    try:
        from distributed.comm import parse_address, parse_host_port
        from distributed.comm.registry import get_backend
    except ImportError:  # pragma: no cover - distributed is a dependency
        raise ExecutorError(
            f"--scheduler {address!r}: the Dask 'distributed' package is not installed"
        ) from None
    try:
        scheme, location = parse_address(address)
        get_backend(scheme)
        if scheme not in _TCP_SCHEMES:
            return  # inproc, ucx: nothing to probe from here; Client() will tell
        host, port = parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise ExecutorError(
            f"--scheduler {address!r} is not a Dask scheduler address ({exc}); "
            "give tcp://HOST:PORT or 'local'"
        ) from None
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise ExecutorError(
            f"cannot reach the Dask scheduler at {address!r} ({why}); nothing was written"
        ) from None
