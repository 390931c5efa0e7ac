"""Writing rendered frames: .mp4 (imageio-ffmpeg, H.264, moov atom first so browsers stream
it), .gif (Pillow), .png (one still), or a folder of numbered PNGs. Frames are consumed one at
a time; every output appears only once complete, with the umask's file mode.

GIF delays are whole centiseconds: frame i lasts round(100 (i+1) / fps) - round(100 i / fps)
cs (3, 3, 4, ... at 30 fps), so the total is exact; browsers clamp delays under 2 cs, so a GIF
is at most `MAX_GIF_FPS` fps. Pillow keeps every GIF frame (one byte a pixel) until the file
is written, so a GIF is also limited to `MAX_GIF_PIXELS` pixels in all."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import SupportsIndex, overload

import numpy as np

from dynsurf.atomic import atomic_dir, atomic_path, file_kind, folder_kind, prepare_output
from dynsurf.errors import InputError
from dynsurf.values import CAPTURE_FPS

MAX_GIF_FPS = 50.0
MAX_GIF_PIXELS = 600_000_000  # frames x width x height (600 MB of palette images in memory)
#: what `overwrite` may replace: a video / image file, or a folder of rendered frames
FILE_KIND = file_kind("video or image file")
FRAMES_KIND = folder_kind("folder of rendered frames", r"frame_[0-9]{5,}\.png")


def output_kind(path: Path) -> str:
    """"mp4" | "gif" | "png" (a single image) | "frames" (a folder of PNGs)."""
    s = path.suffix.lower()
    if s == "" and path.name.lower() in (".mp4", ".gif", ".png"):
        # Path(".mp4").suffix is "": it would silently become a hidden folder of PNG frames
        raise InputError(f"{path.name!r} is only a suffix: give the file a name, e.g. "
                         f"out{path.name}", path=path)
    if s in (".mp4", ".gif", ".png"):
        return s[1:]
    if s == "":
        return "frames"
    raise InputError(
        f"unknown output type {s!r}: use .mp4, .gif, .png (a still) or a folder name for PNG "
        "frames", path=path)


def gif_delays_cs(count: int, fps: float) -> list[int]:
    """Per-frame GIF delays in centiseconds whose running sum tracks the exact time."""
    edges = np.round(np.arange(count + 1) * (100.0 / fps)).astype(np.int64)
    return [int(d) for d in np.diff(edges)]


def check_gif(fps: float, count: int | None = None, size: tuple[int, int] | None = None,
              path: Path | None = None) -> None:
    """Refuse a GIF faster than MAX_GIF_FPS or larger than MAX_GIF_PIXELS."""
    if fps > MAX_GIF_FPS:
        raise InputError(
            f"a GIF plays at most {MAX_GIF_FPS:g} fps (its delays are whole 1/100 s and "
            f"browsers slow down shorter ones), not {fps:g}: choose a lower fps or .mp4",
            path=path)
    if count is not None and size is not None and count * size[0] * size[1] > MAX_GIF_PIXELS:
        raise InputError(
            f"a GIF is assembled in memory: {count} frames of {size[0]}x{size[1]} exceed the "
            f"limit of {MAX_GIF_PIXELS / 1e6:.0f} million pixels; render fewer or smaller "
            "frames, or write .mp4", path=path)


def write_frames(path: str | Path, frames: Iterable[np.ndarray], fps: float,
                 *, overwrite: bool = False, count: int | None = None) -> int:
    """Write an animation; returns the number of frames written. Frames are (H, W, 3) uint8,
    consumed one at a time. `count` (the number of frames, when known) lets a GIF be checked
    against its size limit before any work."""
    path = Path(path)
    kind = output_kind(path)
    prepare_output(path, overwrite=overwrite, kind=FRAMES_KIND if kind == "frames" else FILE_KIND)
    # the capture rate (`render` without --fps) or an output rate the CLI already bounded:
    # any rate frames can be at (values.CAPTURE_FPS)
    fps = CAPTURE_FPS.check(fps, "frame rate", path=path, error=InputError)
    if kind == "mp4":
        n = _write_mp4(path, frames, fps, overwrite)
    elif kind == "gif":
        check_gif(fps, path=path)
        n = _write_gif(path, frames, fps, count, overwrite)
    elif kind == "png":
        import imageio.v3 as iio

        it = iter(frames)
        first = next(it, None)
        if first is None:
            raise InputError("nothing to write: no frames were rendered", path=path)
        n = 1 + sum(1 for _ in it)
        with atomic_path(path, ".png", overwrite=overwrite, kind=FILE_KIND) as tmp:
            iio.imwrite(tmp, first, extension=".png")
    else:
        import imageio.v3 as iio

        n = 0
        with atomic_dir(path, overwrite=overwrite, kind=FRAMES_KIND) as tmp:
            for f in frames:
                iio.imwrite(tmp / f"frame_{n:05d}.png", f, extension=".png")
                n += 1
            if n == 0:
                raise InputError("nothing was written: no frames were rendered", path=path)
    return n


def _write_mp4(path: Path, frames: Iterable[np.ndarray], fps: float, overwrite: bool) -> int:
    import imageio.v2 as iio2

    n = 0
    with atomic_path(path, ".mp4", overwrite=overwrite, kind=FILE_KIND) as tmp:
        writer = iio2.get_writer(
            tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=8,
            macro_block_size=2, pixelformat="yuv420p", ffmpeg_log_level="error",
            output_params=["-movflags", "+faststart"],  # moov before mdat: streams in browsers
        )
        try:
            for f in frames:
                writer.append_data(_even(f))
                n += 1
        finally:
            writer.close()
        if n == 0:
            raise InputError("nothing was written: no frames were rendered", path=path)
    return n


def _write_gif(path: Path, frames: Iterable[np.ndarray], fps: float, count: int | None,
               overwrite: bool) -> int:
    from PIL import Image

    it = iter(frames)
    first = next(it, None)
    if first is None:
        raise InputError("nothing was written: no frames were rendered", path=path)
    h, w = first.shape[:2]
    check_gif(fps, count, (w, h), path)
    seen = [1]

    def rest() -> Iterator[Image.Image]:
        for f in it:
            seen[0] += 1
            if seen[0] * w * h > MAX_GIF_PIXELS:
                check_gif(fps, seen[0], (w, h), path)
            yield Image.fromarray(f)

    # a known count gets the plain list; else Pillow (which asks for frame i's delay after
    # pulling frame i) gets a list that makes each delay as it is asked for
    delays: list[int] = ([10 * d for d in gif_delays_cs(count, fps)] if count is not None
                         else _Delays(fps))
    with atomic_path(path, ".gif", overwrite=overwrite, kind=FILE_KIND) as tmp:
        Image.fromarray(first).save(tmp, format="GIF", save_all=True, append_images=rest(),
                                    duration=delays, loop=0, disposal=1)
    return seen[0]


class _Delays(list[int]):
    """Frame delays in milliseconds (multiples of 10) for any frame index, see gif_delays_cs."""

    def __init__(self, fps: float) -> None:
        super().__init__([0])  # non-empty: Pillow treats an empty list as "no durations"
        self._step = 100.0 / fps

    @overload
    def __getitem__(self, i: SupportsIndex) -> int: ...

    @overload
    def __getitem__(self, i: slice) -> list[int]: ...

    def __getitem__(self, i: SupportsIndex | slice) -> int | list[int]:
        if not isinstance(i, int):
            return super().__getitem__(i)
        return 10 * int(round((i + 1) * self._step) - round(i * self._step))


def read_size(path: str | Path) -> tuple[int, int]:
    """(width, height) of a written video, image or PNG folder, read back from the file."""
    path = Path(path)
    kind = output_kind(path)
    if kind == "mp4":
        import imageio_ffmpeg

        gen = imageio_ffmpeg.read_frames(str(path))
        try:
            meta = next(gen)
        finally:
            gen.close()
        w, h = meta["size"]
        return int(w), int(h)
    from PIL import Image

    target = path if kind != "frames" else min(path.glob("frame_*.png"))
    with Image.open(target) as im:
        return int(im.size[0]), int(im.size[1])


def write_image(path: str | Path, image: np.ndarray, *, overwrite: bool = False) -> None:
    """Write `image` `(H, W, 3)` uint8 RGB atomically (format from the suffix, PNG without)."""
    import imageio.v3 as iio

    path = Path(path)
    prepare_output(path, overwrite=overwrite, kind=FILE_KIND)
    with atomic_path(path, path.suffix or ".png", overwrite=overwrite, kind=FILE_KIND) as tmp:
        iio.imwrite(tmp, image, extension=path.suffix or ".png")


def _even(frame: np.ndarray) -> np.ndarray:
    """H.264 with yuv420p needs even sides: drop a last row/column if odd."""
    h, w = frame.shape[:2]
    return frame[: h - h % 2, : w - w % 2]
