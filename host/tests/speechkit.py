"""Helpers for the speech tests: espeak-ng speech as int16 at 16 kHz, and the tools they need."""

from __future__ import annotations

import multiprocessing
import os
import shutil
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Optional, Sequence

import numpy as np

from hatlink.switching.spoken_script import speak


def espeak() -> str:
    exe = shutil.which("espeak-ng")
    # CI installs it (tools/apt-packages.txt): missing is a failure, never a skip
    assert exe is not None, "espeak-ng is missing: run tools/install-system-deps.sh"
    return exe


def say(text: str, voice: str = "en-us", wpm: int = 175, lead_s: float = 0.3, tail_s: float = 0.3) -> np.ndarray:
    """``text`` spoken by espeak-ng: int16 mono at 16 kHz with silence around it."""
    espeak()
    return speak(text, voice=voice, wpm=wpm, lead_s=lead_s, tail_s=tail_s)


def silence(seconds: float) -> np.ndarray:
    return np.zeros(int(round(seconds * 16000)), dtype=np.int16)


_worker_recognizer: Any = None  #: each worker process's own recogniser


def _start_worker() -> None:
    global _worker_recognizer
    from hatlink.switching.speech import CommandRecognizer

    _worker_recognizer = CommandRecognizer()


def _recognize(path: str) -> Optional[str]:
    return _worker_recognizer.recognize_file(path)


def recognize_files(paths: Sequence[os.PathLike[str] | str], workers: int = 2) -> list[Optional[str]]:
    """``CommandRecognizer().recognize_file`` of every path, in order, on ``workers`` processes.

    The test set's decoding is most of the suite's time; each process has
    its own default recogniser (a result never depends on what that
    recogniser heard before: tested), so the answers are those of one
    recogniser, in half the time on two cores.  Processes are spawned, not
    forked: the test process may hold ROS 2 or asyncio threads by then.
    """
    n = max(1, min(workers, os.cpu_count() or 1))
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_start_worker) as pool:
        return list(pool.map(_recognize, [os.fspath(p) for p in paths], chunksize=4))
