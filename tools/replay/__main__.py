"""Play a recording onto OSC or MQTT as a motion-capture system would stream it.

Run from the repository root::

    python tools/replay RECORDING --to URL [--rate R] [--loop] [--session S]

URLs:

* ``osc://HOST:PORT?layout=flat|markers|qtm`` (``&address=/streamrec/frame`` for
  ``flat`` and ``markers``): one OSC datagram per frame, see :mod:`streamrec.live.codecs.osc`;
  ``qtm`` sends what Qualisys Track Manager sends (millimetres, microsecond timestamps).
* ``mqtt://HOST[:PORT]/TOPIC?payload=json|binary&qos=0|1|2``: one message per frame on
  ``TOPIC`` (default ``mocap/SESSION/frame``), payloads of :mod:`streamrec.live.codecs.frames`.

Frames carry the recording's own times (and frame indices); ``--rate`` scales the pace
(``2`` = twice real time, ``0`` = as fast as possible). A progress bar goes to stderr on a
terminal. Exit status: 0 done, 1 network failure, 2 bad options or recording, 130 on Ctrl-C.
See ``tools/replay/README.md``.

The code lives in :mod:`streamrec.live.playback` (so an installed package has it too, as
``python -m streamrec.live.playback``); this file only names the command ``python tools/replay``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

try:
    import streamrec  # noqa: F401
except ImportError:  # a source tree that was never installed: use it from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from streamrec.live import playback as _replay
from streamrec.live.playback import (  # noqa: F401  (the names this module always had)
    MqttPublisher,
    OscPublisher,
    Progress,
    Publisher,
    Target,
    UsageError,
    parse_target,
    play,
)

PROG = "python tools/replay"


def build_parser() -> argparse.ArgumentParser:
    return _replay.build_parser(PROG)


def main(argv: list[str] | None = None) -> int:
    return _replay.main(argv, PROG)


if __name__ == "__main__":
    sys.exit(main())
