"""Raw websocket clients of a viser server, run in their own process by the live benchmark.

``python -m rehab_app.bench.ws_clients URL N`` opens ``N`` websocket connections with the
``viser-v<version>`` subprotocol the server checks, sends each one camera message (viser
counts a client as connected only after its first ``ViewerCameraMessage``, i.e. once its
3D view exists), prints ``connected N`` and then keeps reading every message, as a
browser tab does, until its standard input is closed. It then prints one JSON line with
the messages and bytes each client received.

They run in a separate process because real clients (browsers) do: only the network
and the CPU are shared with the server, not its interpreter.
"""

from __future__ import annotations

import asyncio
import importlib.metadata
import json
import sys

CAMERA_MESSAGE = {
    "type": "ViewerCameraMessage",
    "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (1.5, -1.5, 1.5),
    "fov": 0.9,
    "near": 0.01,
    "far": 100.0,
    "image_height": 720,
    "image_width": 1280,
    "look_at": (0.0, 0.0, 1.0),
    "up_direction": (0.0, 0.0, 1.0),
}
"""A viewer camera as the browser client sends it (field names of viser's message)."""


async def _client(url: str, subprotocol: str, stats: list[int], ready: asyncio.Event,
                  opened: list[int], total: int) -> None:
    import msgspec
    from websockets.asyncio.client import connect
    from websockets.typing import Subprotocol

    async with connect(url, subprotocols=[Subprotocol(subprotocol)], max_size=None,
                       compression=None, open_timeout=30) as ws:
        await ws.send(msgspec.msgpack.encode(CAMERA_MESSAGE))
        opened[0] += 1
        if opened[0] == total:
            ready.set()
        async for message in ws:
            stats[0] += 1
            stats[1] += len(message)


async def run_clients(url: str, n: int) -> list[list[int]]:
    """Connect ``n`` clients, report, read until stdin closes; per client [messages, bytes]."""
    # The protocol names viser's version; read it from the installed package's metadata
    # (this raw client does not import viser itself).
    subprotocol = f"viser-v{importlib.metadata.version('viser')}"
    stats = [[0, 0] for _ in range(n)]
    ready = asyncio.Event()
    opened = [0]
    tasks = [asyncio.create_task(_client(url, subprotocol, s, ready, opened, n)) for s in stats]
    waiter = asyncio.create_task(ready.wait())
    done, _ = await asyncio.wait([waiter, *tasks], return_when=asyncio.FIRST_COMPLETED)
    if waiter not in done:  # a client ended before all were open: say why
        for task in done:
            error = task.exception()
            if error is not None:
                raise error
        raise ConnectionError("the server closed a connection before all clients were open")
    print(f"connected {n}", flush=True)
    await asyncio.get_running_loop().run_in_executor(None, sys.stdin.read)
    for task in tasks:
        task.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    return stats


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2 or not argv[1].isdigit():
        print("usage: python -m rehab_app.bench.ws_clients ws://HOST:PORT N", file=sys.stderr)
        return 2
    try:
        stats = asyncio.run(run_clients(argv[0], int(argv[1])))
    except Exception as exc:
        print(json.dumps({"error": f"{type(exc).__name__}: {exc}"}), flush=True)
        return 1
    print(json.dumps({"messages": [s[0] for s in stats], "bytes": [s[1] for s in stats]}),
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
