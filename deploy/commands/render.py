"""``tfa render run.mcap --out run.gif``: an animation of a recording, in the paper's style.

Progress goes to stderr: a bar on a terminal, else a line every ``PROGRESS_EVERY`` seconds.
Outputs replace existing files atomically once finished (``deploy.recording.output``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from deploy.commands.progress import throttled_lines
from protocol.errors import ConfigError

#: Wall seconds between progress lines when stderr is not a terminal.
PROGRESS_EVERY = 5.0

HELP = "draw an animation (GIF, or MP4 with ffmpeg) of a recording in the paper's style"
EXAMPLE = ("  tfa render run.mcap --out run.gif\n"
           "  tfa render run.mcap --out run.mp4 --fps 20 --speed 2\n"
           "  tfa render run.mcap --frame-png last.png            # one frame (the last)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="an MCAP file with world states "
                                                     "(tfa sim, tfa spawn --record)")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE",
                        help="the animation to write: .gif (Pillow) or .mp4 (needs ffmpeg); "
                             "an existing file is replaced once the new one is finished")
    parser.add_argument("--fps", type=float, default=10.0, help="frames per second (default 10)")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="recorded seconds per animation second (default 1)")
    parser.add_argument("--trail", type=float, default=5.0, metavar="SECONDS",
                        help="trail length behind each robot (default 5 s)")
    parser.add_argument("--dpi", type=int, default=100,
                        help="resolution (default 100: 800 px wide)")
    parser.add_argument("--max-frames", type=int, default=900,
                        help="speed up a run that would need more frames (default 900)")
    parser.add_argument("--frame-png", type=Path, default=None, metavar="FILE",
                        help="also save one frame as PNG")
    parser.add_argument("--frame-at", type=float, default=None, metavar="SECONDS",
                        help="time of that frame (default: the last state)")


def _check(args: argparse.Namespace) -> None:
    if args.out is None and args.frame_png is None:
        raise ConfigError("nothing to write: give --out FILE (.gif/.mp4) and/or --frame-png FILE")
    for name in ("fps", "speed"):
        if not getattr(args, name) > 0:
            raise ConfigError(f"--{name} must be > 0, got {getattr(args, name)}")
    if args.trail < 0 or args.dpi < 10 or args.max_frames < 2:
        raise ConfigError("--trail must be >= 0, --dpi >= 10 and --max-frames >= 2")
    for path in (args.out, args.frame_png):
        if path is not None and not path.resolve().parent.is_dir():
            raise ConfigError(f"{path}: folder {path.parent} does not exist")


def run(args: argparse.Namespace) -> int:
    from deploy.view.render import (
        Renderer,
        check_format,
        fit_frames,
        load,
        overlay_text,
        render,
        state_at,
    )

    _check(args)
    if args.out is not None:
        check_format(args.out)  # a bad format or a missing ffmpeg fails before any work
    track, scenario, title = load(args.recording)
    renderer = Renderer(track, scenario, title, trail=args.trail, dpi=args.dpi)
    if args.frame_png is not None:
        at = track.times[-1] if args.frame_at is None else args.frame_at
        overlay = renderer.save_png(state_at(track.times, at), args.frame_png)
        print(f"wrote {args.frame_png}: {overlay_text(overlay)}")
    if args.out is None:
        return 0
    speed, frames = fit_frames(track.times, args.fps, args.speed, args.max_frames)
    if speed != args.speed:
        print(f"tfa render: {track.times[-1] - track.times[0]:.1f} s of run at --speed "
              f"{args.speed:g} would need more than {args.max_frames} frames: speed {speed:.3g}")
    err = Console(stderr=True)
    total = len(frames)
    def line(done: int, wall: float) -> str:
        return f"tfa render: frame {done}/{total} ({100 * done / total:.0f}%), wall {wall:.0f} s"

    lines = None if err.is_terminal else throttled_lines(line, PROGRESS_EVERY)
    with Progress(TextColumn("render"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  console=err, transient=True, disable=not err.is_terminal) as bar:
        task = bar.add_task("render", total=len(frames))

        def progress(done: int) -> None:
            bar.update(task, completed=done)
            if lines is not None:
                lines(done)

        last = render(renderer, frames, args.out, args.fps, progress=progress)
    print(f"wrote {args.out}: {len(frames)} frames at {args.fps:g} fps, speed {speed:.3g}; "
          f"last: {overlay_text(last)}")
    return 0
