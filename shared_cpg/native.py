"""Quiet native libraries: what OpenCV and FFmpeg print on their own never reaches the user.

A video or camera that cannot be opened is reported by our one line (exit 2). FFmpeg logs its
own errors ("moov atom not found") through ``av_log`` and OpenCV probes cameras with warnings,
both straight to file descriptor 2, before our message. :func:`quiet_native` sets FFmpeg's log
level for OpenCV's backend (``OPENCV_FFMPEG_LOGLEVEL``, read when a capture is created; a value
the user set is kept) and sends descriptor 2 to ``/dev/null`` while a source is opened or read.
Standard library only: the firmware and the tracker both use it around every ``VideoCapture``.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

#: FFmpeg's AV_LOG_QUIET.
FFMPEG_QUIET = "-8"


@contextlib.contextmanager
def quiet_native() -> Iterator[None]:
    """Silence FFmpeg's and OpenCV's native output (file descriptor 2) inside the block."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", FFMPEG_QUIET)
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "wb") as devnull:
            sys.stderr.flush()
            os.dup2(devnull.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
