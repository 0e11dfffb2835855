"""Previews of a run's video: a contact sheet of a few frames, and a short animation.

``preview.png`` (:func:`contact_sheet`) is written by every run with video; the README's
animated preview comes from an existing ``video.mp4`` (:func:`animation`)::

    python -m robots.preview out/transport docs/img   # preview.png, preview.webp, 2 frames
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from controllers.errors import BadValue

#: Frames on a contact sheet, at equal steps from the first to the last frame.
SHEET_FRAMES = 6


def contact_sheet(frames, columns: int = 3, scale: float = 0.5) -> np.ndarray:
    """Frames side by side, each scaled and captioned with its time (top right).

    Args:
        frames: (t [s], (H, W, 3) uint8) pairs, all of one size.
        columns: frames per row.
        scale: size of each frame on the sheet relative to the original.
    Returns:
        (rows * h, columns * w, 3) uint8 with h, w the scaled frame size.
    """
    frames = list(frames)
    if not frames:
        raise BadValue("contact_sheet needs at least one frame")
    h0, w0 = frames[0][1].shape[:2]
    w, h = max(1, round(w0 * scale)), max(1, round(h0 * scale))
    rows = -(-len(frames) // columns)
    sheet = Image.new("RGB", (columns * w, rows * h), (18, 20, 26))
    draw = ImageDraw.Draw(sheet)
    for k, (t, img) in enumerate(frames):
        x, y = (k % columns) * w, (k // columns) * h
        sheet.paste(Image.fromarray(img).resize((w, h), Image.LANCZOS), (x, y))
        draw.rectangle([x + w - 64, y, x + w, y + 16], fill=(18, 20, 26))
        draw.text((x + w - 60, y + 2), f"t = {t:.1f} s", fill=(235, 235, 235))
    return np.asarray(sheet)


def animation(video: Path | str, out: Path | str, fps: float = 8.0, width: int = 400,
              max_seconds: float | None = None) -> Path:
    """An animated WebP or GIF (by ``out``'s suffix) of an mp4, subsampled to ``fps`` and
    scaled to ``width`` px; returns ``out``."""
    import imageio.v3 as iio

    meta = iio.immeta(video)
    src_fps = float(meta.get("fps", 30.0))
    step = max(1, round(src_fps / fps))
    images = []
    for k, frame in enumerate(iio.imiter(video)):
        if max_seconds is not None and k / src_fps > max_seconds:
            break
        if k % step == 0:
            im = Image.fromarray(frame)
            images.append(im.resize((width, round(im.height * width / im.width)), Image.LANCZOS))
    if not images:
        raise BadValue(f"{video} has no frames")
    out = Path(out)
    duration = int(round(1000 * step / src_fps))
    kw = {"quality": 60, "method": 4} if out.suffix.lower() == ".webp" else {"optimize": True}
    images[0].save(out, save_all=True, append_images=images[1:], duration=duration, loop=0,
                   **kw)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m robots.preview",
                                description="README images of a run with video")
    p.add_argument("run", type=Path, help="output folder of `detc run` (video.mp4, preview.png)")
    p.add_argument("dest", type=Path, help="folder for preview.png, preview.webp, frame_*.png")
    p.add_argument("--frames", type=float, nargs="*", default=[4.0, 12.0],
                   help="times [s] of the single frames to save")
    args = p.parse_args(argv)
    import imageio.v3 as iio

    args.dest.mkdir(parents=True, exist_ok=True)
    shutil.copy(args.run / "preview.png", args.dest / "preview.png")
    out = animation(args.run / "video.mp4", args.dest / "preview.webp")
    fps = float(iio.immeta(args.run / "video.mp4").get("fps", 30.0))
    for t in args.frames:
        frame = iio.imread(args.run / "video.mp4", index=int(round(t * fps)))
        iio.imwrite(args.dest / f"frame_{t:04.1f}s.png", frame)
    print(f"wrote {args.dest}/preview.png, {out.name} ({out.stat().st_size / 1e6:.1f} MB), "
          f"{len(args.frames)} frames")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
