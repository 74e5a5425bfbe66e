"""The live view: a web page of the stream, its symbols and its events (``--view``)."""

from __future__ import annotations

import sys
from typing import Any

from streamrec.live.view.hub import ViewHub
from streamrec.live.view.server import ViewServer, parse_view_address

__all__ = ["ViewHub", "ViewServer", "parse_view_address", "start_view"]


async def start_view(model: Any, host: str, port: int, teacher: Any = None) -> ViewServer:
    """The live view's hub and server for ``model`` on ``host:port``, started (its URL
    printed on stderr); the hub is the pipeline's sink (``server.hub``). With a
    ``teacher`` (:class:`~streamrec.live.teaching.Teacher`) the page can teach too."""
    sk = model.skeleton_map()
    hub = ViewHub(model.canonical, model.body_frame.up, mapper=None if sk is None else sk.apply)
    server = ViewServer(hub, host, port, teach=None if teacher is None else teacher.command)
    if teacher is not None:
        teacher.listeners.append(lambda text: hub.teaching(text, teacher.examples))
        hub.teaching(f"teaching: {teacher.examples} examples in {teacher.directory}",
                     teacher.examples)  # fmt: skip
    await server.start()
    print(f"streamrec: live view at {server.url}", file=sys.stderr, flush=True)
    return server
