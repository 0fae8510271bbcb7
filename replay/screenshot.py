"""A picture of a recording in the real rerun viewer, taken headlessly (for the docs).

    python -m replay.screenshot run.rrd picture.png --step 300

It starts `rerun --headless` on localhost, opens the recording, moves the time
cursor and saves the viewer's screenshot. The headless viewer needs a Vulkan
adapter: a GPU, or Mesa's software `lavapipe` (Debian: `mesa-vulkan-drivers`).
"""

from __future__ import annotations

import argparse
import subprocess
import time
from pathlib import Path
from typing import Any

from replay.viewer import check_recording, rerun_binary


def screenshot(
    recording: Path, png: Path, step: int | None, port: int = 9879, size: str = "1400x800"
) -> None:
    """Save a screenshot of the whole viewer showing `recording` at global step `step`."""
    from rerun.experimental import ViewerClient

    command = [str(rerun_binary()), "--headless", "--bind", "127.0.0.1", "--port", str(port)]
    viewer = subprocess.Popen(
        [*command, "--window-size", size, "--hide-welcome-screen"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        client = _connect(ViewerClient, port, viewer)
        client.open(str(check_recording(recording).resolve()))
        time.sleep(3)  # let the viewer load the file and lay out the views
        if step is not None:
            client.set_time("step", sequence=step, play_state="paused")
            time.sleep(1)
        client.save_screenshot(str(png.resolve()))
    finally:
        viewer.terminate()
        viewer.wait(10)


def _connect(client_type: Any, port: int, viewer: subprocess.Popen[bytes]) -> Any:
    for _ in range(30):
        if viewer.poll() is not None:
            raise RuntimeError(
                f"the headless rerun viewer exited with code {viewer.returncode} (no Vulkan adapter?)"
            )
        try:
            return client_type.connect(f"rerun+http://127.0.0.1:{port}/proxy")
        except ConnectionError:
            time.sleep(0.5)
    raise RuntimeError(f"could not connect to the headless rerun viewer on port {port}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--step", type=int, default=None, help="global step to show (default: the end)")
    parser.add_argument("--size", default="1400x800", help="window size in points (default: 1400x800)")
    args = parser.parse_args()
    screenshot(args.recording, args.png, args.step, size=args.size)


if __name__ == "__main__":
    main()
