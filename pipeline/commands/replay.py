"""The body of `timbrel replay`: a dataset folder into a rerun recording, or a recording into the viewer."""

from __future__ import annotations

import argparse

from pipeline.commands.errors import CliError
from pipeline.commands.options import show_progress


def cmd_replay(args: argparse.Namespace) -> int:
    path = args.path
    if path.is_dir():
        if args.out is None:
            raise CliError(
                f"{path} is a dataset folder: say where to write the recording with --out FILE.rrd"
            )
        from replay.dataset import dataset_to_recording

        episodes, steps = dataset_to_recording(path, args.out, progress=show_progress(args))
        print(
            f"wrote {args.out}: {episodes} episodes, {steps} steps; open it with `timbrel replay {args.out}`"
        )
        return 0
    if args.out is not None:
        raise CliError(f"--out turns a dataset folder into a recording, but {path} is not a folder")
    from replay import viewer

    if args.summary:
        print(viewer.format_summary(path, viewer.read_summary(path)))
        return 0
    return viewer.open_viewer(path, web=args.web, port=args.port)
