"""The live view's web server (``--view HOST:PORT``; needs aiohttp).

An aiohttp application on the pipeline's own event loop: ``/`` the page, ``/view.js``
and ``/view.css`` its script and style (shipped in the package, nothing fetched at run
time, no build step), ``/ws`` a WebSocket that sends the hub's snapshot, then everything
new; each text frame is a JSON array of the messages queued since the last one. The page
is read-only: it may say which session it shows (``{"watch": SESSION}``, whose poses then
come to it), and anything else it sends is ignored; with ``run --teach`` it may also send
the teacher's commands (``{"teach": "record", "label": LABEL, "session": SESSION}``,
``stop``, ``cancel``, ``train``: :mod:`streamrec.live.teaching`). Loopback by default;
another address is served only when given, with a warning in the log.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import json
import logging
from collections.abc import Callable
from importlib import resources
from typing import Any

from streamrec.errors import ConfigError, SourceError
from streamrec.live.sessions import session_problem
from streamrec.live.view.hub import END, Page, ViewHub

__all__ = ["ViewServer", "parse_view_address"]

log = logging.getLogger(__name__)

_FILES = {"/": ("index.html", "text/html"), "/view.js": ("view.js", "text/javascript"),
          "/view.css": ("view.css", "text/css")}  # fmt: skip


def parse_view_address(text: str, option: str = "--view") -> tuple[str, int]:
    """``HOST:PORT`` (``PORT`` alone: loopback) as ``(host, port)``; ConfigError naming
    ``option`` else."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = "127.0.0.1", text
    host = host.strip("[]") or "127.0.0.1"
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConfigError(f"{option} {text!r}: HOST:PORT with a port 0-65535, e.g. 127.0.0.1:8080")
    return host, int(port)


def _message(text: str) -> dict[str, Any]:
    try:
        obj = json.loads(text)
    except ValueError:
        return {}
    return obj if isinstance(obj, dict) else {}


def _watched(obj: dict[str, Any]) -> str | None:
    """The session of a page's ``{"watch": SESSION}``; None for anything else."""
    name = obj.get("watch")
    return name if isinstance(name, str) and session_problem(name) is None else None


def _teach_command(obj: dict[str, Any]) -> tuple[str, list[object]] | None:
    """A page's ``{"teach": VERB, "label": ..., "session": ...}`` as the teacher's verb
    and arguments; None for anything else."""
    verb = obj.get("teach")
    if not isinstance(verb, str):
        return None
    args: list[object] = []
    if verb == "record":
        args.append(str(obj.get("label", "")))
    if verb != "train" and isinstance(obj.get("session"), str) and obj["session"]:
        args.append(obj["session"])
    return verb, args


def _waiting(page: Page, first: str, most: int = 512) -> list[str]:
    """``first`` and the messages queued behind it (up to ``most``, up to END): one
    WebSocket frame, one write, however many messages came in since the last one."""
    out = [first]
    while out[-1] != END and len(out) < most:
        try:
            out.append(page.queue.get_nowait())
        except asyncio.QueueEmpty:
            break
    return out


def _loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class ViewServer:
    """Serves ``hub`` on ``host:port`` (port 0: a free one, :attr:`port` once started)."""

    def __init__(
        self,
        hub: ViewHub,
        host: str = "127.0.0.1",
        port: int = 8080,
        *,
        teach: Callable[[str, list[object]], object] | None = None,
    ) -> None:
        self.hub = hub
        self.teach = teach  # the teacher's commands, where the run teaches
        self.host = host
        self.port = port
        self._runner: Any = None
        self._tasks: set[asyncio.Task[None]] = set()

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    async def start(self) -> None:
        try:
            from aiohttp import web
        except ImportError as exc:
            raise SourceError("--view needs aiohttp: pip install 'streamrec[view]'") from exc
        app = web.Application()
        for path in _FILES:
            app.router.add_get(path, self._file)
        app.router.add_get("/ws", self._socket)
        self._runner = web.AppRunner(app, access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        try:
            await site.start()
        except OSError as exc:
            await self._runner.cleanup()
            raise SourceError(
                f"--view cannot listen on {self.host}:{self.port}: {exc.strerror or exc}"
            ) from exc
        addresses = self._runner.addresses  # (the bound port, for port 0)
        if addresses:
            self.port = int(addresses[0][1])
        if not _loopback(self.host):
            log.warning(
                "live view on %s: reachable beyond this machine, by anyone who can reach "
                "that address (%s); bind 127.0.0.1 unless you mean it",
                self.url,
                "who can record examples and train" if self.teach else "read-only",
            )

    async def close(self) -> None:
        await self.hub.aclose()
        await asyncio.sleep(0.05)  # (the pages' last messages)
        for task in list(self._tasks):
            task.cancel()
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None

    async def _file(self, request: Any) -> Any:
        from aiohttp import web

        name, kind = _FILES[request.path]
        body = resources.files(__package__).joinpath("static", name).read_bytes()
        return web.Response(body=body, content_type=kind, headers={"Cache-Control": "no-cache"})

    async def _socket(self, request: Any) -> Any:
        from aiohttp import WSMsgType, web

        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)
        page = self.hub.connect()
        task = asyncio.current_task()
        if task is not None:
            self._tasks.add(task)

        async def drain_input() -> None:  # which session it shows; teaching where on
            async for msg in ws:
                if msg.type in (WSMsgType.CLOSE, WSMsgType.ERROR):
                    break
                if msg.type != WSMsgType.TEXT:
                    continue
                obj = _message(msg.data)
                if (session := _watched(obj)) is not None:
                    self.hub.watch(page, session)
                elif self.teach is not None and (command := _teach_command(obj)) is not None:
                    self.teach(*command)

        reader = asyncio.create_task(drain_input())
        try:
            while not ws.closed and not reader.done():
                get = asyncio.ensure_future(page.queue.get())
                done, _ = await asyncio.wait({get, reader}, return_when=asyncio.FIRST_COMPLETED)
                if get not in done:
                    get.cancel()
                    break
                batch = _waiting(page, get.result())
                await ws.send_str("[" + ",".join(batch) + "]")
                if batch[-1] == END:
                    break
        except (ConnectionError, RuntimeError):
            pass  # the page went away
        finally:
            self.hub.disconnect(page)
            reader.cancel()
            with contextlib.suppress(Exception):
                await ws.close()
            if task is not None:
                self._tasks.discard(task)
        return ws
