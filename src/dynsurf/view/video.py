"""Writing rendered frames: .mp4 (imageio-ffmpeg, H.264), .gif (imageio/pillow), .png (one
still), or a folder of numbered PNGs. Every output appears only once complete."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from dynsurf.atomic import atomic_dir, file_kind, folder_kind, output_errors, prepare_output
from dynsurf.errors import InputError

VIDEO_SUFFIXES = (".mp4", ".gif")
#: what `overwrite` may replace: a video / image file, or a folder of rendered frames
FILE_KIND = file_kind("video or image file")
FRAMES_KIND = folder_kind("folder of rendered frames", r"frame_[0-9]{5,}\.png")


def output_kind(path: Path) -> str:
    """"mp4" | "gif" | "png" (a single image) | "frames" (a folder of PNGs)."""
    s = path.suffix.lower()
    if s in (".mp4", ".gif", ".png"):
        return s[1:]
    if s == "":
        return "frames"
    raise InputError(
        f"unknown output type {s!r}: use .mp4, .gif, .png (a still) or a folder name for PNG "
        "frames", path=path)


@contextlib.contextmanager
def _temp_sibling(path: Path, suffix: str):
    with output_errors(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{suffix}",
                                   dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_frames(path: str | Path, frames: Iterable[np.ndarray], fps: float,
                 *, overwrite: bool = False) -> int:
    """Write an animation; returns the number of frames written. Frames are (H, W, 3) uint8,
    consumed one at a time (mp4 and PNG folders stream; a gif is assembled in memory)."""
    import imageio.v2 as iio2
    import imageio.v3 as iio

    path = Path(path)
    kind = output_kind(path)
    prepare_output(path, overwrite=overwrite, kind=FRAMES_KIND if kind == "frames" else FILE_KIND)
    n = 0
    if kind == "mp4":
        with _temp_sibling(path, ".mp4") as tmp:
            writer = iio2.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                     quality=8, macro_block_size=2, pixelformat="yuv420p")
            try:
                for f in frames:
                    writer.append_data(_even(f))
                    n += 1
            finally:
                writer.close()
    elif kind == "gif":
        imgs = list(frames)
        n = len(imgs)
        with _temp_sibling(path, ".gif") as tmp:
            iio.imwrite(tmp, np.stack(imgs), extension=".gif", duration=1000.0 / fps, loop=0)
    elif kind == "png":
        first = None
        for f in frames:
            first = f if first is None else first
            n += 1
        if first is None:
            raise InputError("nothing to write: no frames were rendered", path=path)
        with _temp_sibling(path, ".png") as tmp:
            iio.imwrite(tmp, first, extension=".png")
    else:
        with atomic_dir(path, overwrite=overwrite, kind=FRAMES_KIND) as tmp:
            for f in frames:
                iio.imwrite(tmp / f"frame_{n:05d}.png", f, extension=".png")
                n += 1
    if n == 0:
        raise InputError("nothing was written: no frames were rendered", path=path)
    return n


def write_image(path: str | Path, image: np.ndarray, *, overwrite: bool = False) -> None:
    import imageio.v3 as iio

    path = Path(path)
    prepare_output(path, overwrite=overwrite, kind=FILE_KIND)
    with _temp_sibling(path, path.suffix or ".png") as tmp:
        iio.imwrite(tmp, image, extension=path.suffix or ".png")


def _even(frame: np.ndarray) -> np.ndarray:
    """H.264 with yuv420p needs even sides: drop a last row/column if odd."""
    h, w = frame.shape[:2]
    return frame[: h - h % 2, : w - w % 2]
