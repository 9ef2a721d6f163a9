"""The keep-alive race, measured with the client library's transport (httpx, default limits).

    python scripts/keepalive_race.py http://127.0.0.1:8000 [--connections 200] [--rounds 3]

Opens ``connections`` pooled connections to a running server (one ``GET /v1/model`` each), lets
them go idle, then asks again on each just under httpx's keep-alive expiry (5 s: the last 40 ms
of it, spread over the connections), ``rounds`` times. A server whose idle timeout is not above
the client's closes some of them as the request arrives: ``RemoteProtocolError``, no answer
(``CURVE_KEEP_ALIVE_S=5`` here); prints the outcomes by status or error.
"""

from __future__ import annotations

import argparse
import asyncio
import json
from collections import Counter

import httpx

SPREAD_S = 0.04


async def measure(url: str, connections: int, rounds: int) -> Counter[str]:
    seen: Counter[str] = Counter()
    limits = httpx.Limits(max_connections=connections, max_keepalive_connections=connections)
    expiry = limits.keepalive_expiry or 0.0
    async with httpx.AsyncClient(base_url=url, limits=limits, timeout=60) as client:

        async def ask(idle_s: float = 0.0) -> None:
            await asyncio.sleep(idle_s)
            try:
                seen[str((await client.get("/v1/model")).status_code)] += 1
            except httpx.HTTPError as exc:
                seen[type(exc).__name__] += 1

        await asyncio.gather(*(ask() for _ in range(connections)))
        for _ in range(rounds):
            idle = [expiry - SPREAD_S * k / connections for k in range(connections)]
            await asyncio.gather(*(ask(s) for s in idle))
    return seen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("url")
    parser.add_argument("--connections", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    print(json.dumps(asyncio.run(measure(args.url, args.connections, args.rounds))))


if __name__ == "__main__":
    main()
