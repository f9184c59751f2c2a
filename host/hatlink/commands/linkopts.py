"""Command-line options shared by the commands that open a hat link (a SOURCE URL)."""

from __future__ import annotations

import argparse


def add_link_options(p: argparse.ArgumentParser) -> None:
    """Add ``--any`` (accept an unpaired BLE hat) to a command that takes a link URL."""
    p.add_argument(
        "--any", action="store_true",
        help="ble: accept a hat this computer has not paired with (a warning is logged; its frames are "
        "not protected against a device copying its name). Same as adding ?any=1 to the URL",
    )
    p.add_argument(
        "--adapter-wait", type=float, default=None, metavar="S",
        help="ble: how long to wait for a Bluetooth adapter that is not there yet (bluetoothd not running: "
        "just after boot, during `systemctl restart bluetooth`) before giving up, showing progress meanwhile "
        "(default 30 s; 0: fail at once; inf: wait for ever; Ctrl-C stops the wait). Same as ?adapter_wait=S",
    )


def link_url(url: str, args: argparse.Namespace) -> str:
    """The URL to open: ``url`` with what the shared options ask for (``--any``, ``--adapter-wait``)."""
    if getattr(args, "any", False):
        from ..link.ble import allow_unpaired

        url = allow_unpaired(url)
    wait = getattr(args, "adapter_wait", None)
    if wait is not None:
        from ..link.ble import with_adapter_wait

        url = with_adapter_wait(url, wait)
    return url
