"""Frame sources: an image, a folder of images, a video file or a camera; frames come out RGB."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from edgenavmamba.errors import EdgeNavError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")


def read_image(path: Path) -> np.ndarray | None:
    """RGB uint8 image, or None if it cannot be decoded."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return None if image is None else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def camera_index(source: str | int | os.PathLike) -> int | None:
    """The camera index a source names (``0``, ``"1"``), or None for a path."""
    if isinstance(source, int):
        return source
    text = str(source)
    return int(text) if text.isdigit() else None


def open_capture(target: int | str):
    """``cv2.VideoCapture(target)`` without OpenCV's own warnings on stderr (a failure becomes our one-line error)."""
    import cv2

    logging = getattr(getattr(cv2, "utils", None), "logging", None)
    previous = logging.getLogLevel() if logging is not None else None
    if logging is not None:
        logging.setLogLevel(logging.LOG_LEVEL_ERROR)
    try:
        return cv2.VideoCapture(target)
    finally:
        if logging is not None:
            logging.setLogLevel(previous)


def _capture_frames(capture, name: str, what: str) -> Iterator[tuple[str, np.ndarray]]:
    import cv2

    try:
        ok, frame = capture.read() if capture.isOpened() else (False, None)
        if not ok:
            raise EdgeNavError(f"{name}: cannot read a frame from this {what}")
        index = 0
        while ok:
            yield f"frame_{index:06d}", cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
            ok, frame = capture.read()
            index += 1
    finally:
        capture.release()


def frames(source: str | int | os.PathLike) -> Iterator[tuple[str, np.ndarray]]:
    """``(name, RGB image)`` for an image, every image of a folder (sorted by name), every frame of a
    video, or a camera (an integer index, opened with ``cv2.VideoCapture``) until it stops.

    A source that cannot be read is an :class:`EdgeNavError` naming it, raised before the first frame.
    """
    index = camera_index(source)
    if index is not None:
        yield from _capture_frames(
            open_capture(index), f"camera {index}", "camera (no such device, in use, or no permission)"
        )
        return
    source = Path(source)
    if source.is_dir():
        paths = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not paths:
            raise EdgeNavError(f"{source}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
    elif not source.exists():
        raise EdgeNavError(f"{source}: no such file or folder; pass an image, a folder of images, a video or a camera")
    elif source.suffix.lower() in IMAGE_SUFFIXES:
        paths = [source]
    elif source.suffix.lower() in VIDEO_SUFFIXES:
        yield from _capture_frames(
            open_capture(str(source)), str(source), "video (missing, corrupt or unsupported codec)"
        )
        return
    else:
        raise EdgeNavError(
            f"{source}: not an image, a folder of images or a video ({', '.join(VIDEO_SUFFIXES)}), nor a camera index"
        )
    for path in paths:
        image = read_image(path)
        if image is None:
            raise EdgeNavError(f"{path}: corrupt or unreadable image")
        yield path.name, image
