"""Camera capture for a real robot: OpenCV's ``VideoCapture`` behind a freshness guarantee.

``CaptureCamera(source)`` reads frames in a thread from a device index (``"0"``), a video file
or a stream URL (``http://127.0.0.1:8080/stream.mjpg``, the emulator's MJPEG stream). Every
frame is stamped with the monotonic time it arrived. :meth:`CaptureCamera.frame` hands back
only a frame that arrived after the time asked for and is younger than ``max_age_s``;
otherwise it raises :class:`CameraError`: a failed read never yields a stale frame. After
``reopen_after`` failed reads in a row the capture is released and opened again, with an
exponential back-off between attempts (``backoff_s`` doubling up to ``max_backoff_s``).

Each frame is converted to the model's camera geometry: resized to ``(height_px,
width_px)`` with area interpolation and turned grey (OpenCV's BGR-to-grey weights) unless
``color``. The geometry of the lens is not changed: a model learned with the fish-eye camera
(``camera.fisheye``, an equidistant projection of the horizontal field of view
``camera.fov_deg``) needs a real lens of the same projection and field of view, mounted at
the same height and tilt; the model file records the camera it learned from.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np


class CameraError(RuntimeError):
    """No fresh frame from the camera."""


def _open_cv(source: str):
    import cv2

    src: Any = int(source) if str(source).isdigit() else str(source)
    cap = cv2.VideoCapture(src)
    cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
    return cap


def to_geometry(frame: np.ndarray, height_px: int, width_px: int, color: bool) -> np.ndarray:
    """``frame`` (BGR or grey, any size) as the model's camera image: uint8, ``(height_px,
    width_px)`` grey or ``(height_px, width_px, 3)`` RGB."""
    import cv2

    img = np.asarray(frame)
    if img.dtype != np.uint8:
        raise CameraError(f"camera frame of dtype {img.dtype}; expected uint8")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.shape[:2] != (height_px, width_px):
        img = cv2.resize(img, (width_px, height_px), interpolation=cv2.INTER_AREA)
    if color:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB if img.ndim == 2 else cv2.COLOR_BGR2RGB)
    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


class CaptureCamera:
    """Fresh frames from an OpenCV source (module docstring). ``opener(source)`` returns an
    object with ``isOpened()``, ``read() -> (ok, frame)`` and ``release()`` (default:
    ``cv2.VideoCapture``; tests pass a scripted one)."""

    def __init__(
        self,
        source: str,
        height_px: int = 60,
        width_px: int = 80,
        color: bool = False,
        max_age_s: float = 0.5,
        reopen_after: int = 5,
        backoff_s: float = 0.2,
        max_backoff_s: float = 5.0,
        opener: Callable[[str], Any] | None = None,
    ):
        self.source = str(source)
        self.shape = (int(height_px), int(width_px))
        self.color = bool(color)
        self.max_age_s = float(max_age_s)
        self.reopen_after = int(reopen_after)
        self.backoff_s, self.max_backoff_s = float(backoff_s), float(max_backoff_s)
        self.opener = opener or _open_cv
        self.stats = {"frames": 0, "failed_reads": 0, "reopens": 0, "stale_refusals": 0}
        self._lock = threading.Condition()
        self._latest: tuple[float, np.ndarray] | None = None
        self._stop = threading.Event()
        self._cap = None
        self._thread = threading.Thread(target=self._run, name="camera", daemon=True)
        self._thread.start()

    def _open(self) -> bool:
        try:
            cap = self.opener(self.source)
        except Exception:
            return False
        if cap is None or not cap.isOpened():
            return False
        self._cap = cap
        return True

    def _release(self) -> None:
        if self._cap is not None:
            try:
                self._cap.release()
            finally:
                self._cap = None

    def _run(self) -> None:
        delay, failures = self.backoff_s, 0
        while not self._stop.is_set():
            if self._cap is None and not self._open():
                self._stop.wait(delay)
                delay = min(delay * 2, self.max_backoff_s)
                continue
            try:
                ok, frame = self._cap.read()
            except Exception:
                ok, frame = False, None
            if not ok or frame is None:
                failures += 1
                self.stats["failed_reads"] += 1
                with self._lock:
                    self._latest = None  # a failed read leaves no frame to hand back
                if failures >= self.reopen_after:
                    self._release()
                    self.stats["reopens"] += 1
                    failures = 0
                    self._stop.wait(delay)
                    delay = min(delay * 2, self.max_backoff_s)
                else:
                    self._stop.wait(0.01)
                continue
            failures, delay = 0, self.backoff_s
            try:
                img = to_geometry(frame, *self.shape, self.color)
            except Exception:
                self.stats["failed_reads"] += 1
                continue
            with self._lock:
                self._latest = (time.monotonic(), img)
                self.stats["frames"] += 1
                self._lock.notify_all()

    def frame(self, after_s: float, timeout_s: float) -> tuple[float, np.ndarray]:
        """(arrival time, image) of a frame that arrived after ``after_s`` (monotonic) and is
        younger than ``max_age_s``, waiting up to ``timeout_s``; :class:`CameraError` if none."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while True:
                now = time.monotonic()
                got = self._latest
                if got is not None and got[0] > after_s and now - got[0] <= self.max_age_s:
                    return got[0], got[1].copy()
                if now >= deadline:
                    self.stats["stale_refusals"] += 1
                    raise CameraError(
                        f"camera {self.source}: no frame newer than {now - after_s:.2f} s "
                        f"(and younger than {self.max_age_s} s)"
                    )
                self._lock.wait(deadline - now)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self._release()
