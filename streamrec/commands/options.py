"""``KEY=VALUE`` options of the command line (``train --pose ...``, ``--body ...``), typed
by the defaults of their model section (:mod:`streamrec.model_options`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from streamrec.errors import ConfigError
from streamrec.model_options import BODY_DEFAULTS, POSE_DEFAULTS


def parse_option(pair: str, defaults: Mapping[str, Any], what: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` (command lines) as an option of ``defaults``, typed as its default:
    a number, one of ``0 1 true false yes no on off`` for a switch, the text for a string.
    Keys whose default is ``None`` cannot be set this way. A clear :class:`ConfigError`
    naming ``what`` otherwise (ranges are the option checks' business)."""
    key, sep, text = pair.partition("=")
    key, text = key.strip(), text.strip()
    known = sorted(k for k, v in defaults.items() if v is not None)
    if not sep or key not in known:
        raise ConfigError(f"{what} option wants KEY=VALUE with KEY one of {known}, got {pair!r}")
    default = defaults[key]
    if isinstance(default, bool):
        words = {"1": True, "true": True, "yes": True, "on": True,
                 "0": False, "false": False, "no": False, "off": False}  # fmt: skip
        if text.lower() not in words:
            raise ConfigError(f"{what} option {key} must be true or false, got {text!r}")
        return key, words[text.lower()]
    if isinstance(default, str):
        return key, text
    try:
        number = float(text)
    except ValueError:
        raise ConfigError(f"{what} option {key} must be a number, got {text!r}") from None
    if isinstance(default, int):
        if not number.is_integer():
            raise ConfigError(f"{what} option {key} takes a whole number, got {text!r}")
        return key, int(number)
    return key, number


def parse_body_option(pair: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` as an option of the body section (:func:`parse_option`)."""
    return parse_option(pair, BODY_DEFAULTS, "body")


def parse_pose_option(pair: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` as an option of the pose section
    (:func:`parse_option`)."""
    return parse_option(pair, POSE_DEFAULTS, "pose")
