"""Decode and detect the images of a bundle concurrently, bounded by the cores and by memory.

OpenCV releases the GIL while it decodes (``imdecode``) and detects markers, so a thread pool
overlaps the images on a multi-core machine. At most ``max_decoded`` decoded images are alive at
once (a 24.6 Mpx RGB image is ~74 MB; the bytes of every image are held by the
:class:`~chaincal.bundle.ImageSource` anyway); a decoded image is dropped as soon as its plates
are detected, only the detections (and the image's size) are kept. Each image is decoded once,
and its SHA-256 is taken in the same thread (hashlib releases the GIL too).

Errors are raised in the order of ``names`` (the first missing or unreadable image in bundle
order), as a sequential loop would.

:class:`EarlyDetection` starts the same work for a bundle folder from its raw ``session.json``,
before the bundle is validated: ``chaincal run`` builds and checks the pydantic models
meanwhile, and takes the detections when the validated plates are those it searched for.

This module imports no pydantic (only OpenCV and numpy through :mod:`chaincal.markers`).
"""

from __future__ import annotations

import os
import queue
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Mapping, Sequence

from .imagefiles import decode_image, folder_fetch, sha256
from .markers import BoardGeometry, PlateDetection, detect_plates

if TYPE_CHECKING:  # typing only: the bundle module builds pydantic models
    from .bundle import ImageSource

#: Decoded images alive at once at most (docs/benchmarks.md).
MAX_DECODED = 2


def default_workers() -> int:
    """Threads: the cores this process may use, at most ``MAX_DECODED``."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_DECODED))


def detect_images(images: "ImageSource", plates: Mapping[str, object], names: Sequence[str],
                  report: Callable[[float, str], None] | None = None, workers: int | None = None,
                  max_decoded: int = MAX_DECODED,
                  sizes: dict[str, tuple[int, int]] | None = None) -> dict[str, dict[str, PlateDetection]]:
    """Plate detections of every image in ``names`` (each decoded once, then dropped).

    Parameters
    ----------
    images : source of the image bytes.
    plates : plate name -> spec (every plate is searched in every image).
    names : image names (bundle paths), in bundle order.
    report : progress callback ``(fraction 0..1, message)``, called from the calling thread.
    workers : threads (default :func:`default_workers`); 1 runs in the calling thread.
    max_decoded : decoded images alive at once at most.
    sizes : if given, filled with image name -> (width, height) [px] of the decoded pixels.

    Returns
    -------
    dict image name -> (plate name -> PlateDetection).

    Raises
    ------
    ImageError
        The first image of ``names`` that is missing or cannot be decoded.
    """
    names = list(dict.fromkeys(names))
    workers = default_workers() if workers is None else max(1, int(workers))
    slots = threading.BoundedSemaphore(max(1, int(max_decoded)))

    def one(name: str) -> dict[str, PlateDetection]:
        images.raw(name)  # read (and fail on a missing image) before taking a slot
        with slots:  # the decoded image lives only inside this block
            img = images.decode(name)
            found = detect_plates(img, plates)
            size = (int(img.shape[1]), int(img.shape[0]))
            del img
        if sizes is not None:
            sizes[name] = size
        images.sha256(name)  # off the calling thread (the result lists every image's digest)
        return found

    out: dict[str, dict[str, PlateDetection]] = {}
    if workers == 1 or len(names) <= 1:
        for k, n in enumerate(names):
            if report:
                report(k / max(len(names), 1), f"decoding and detecting {n}")
            out[n] = one(n)
        return out
    with ThreadPoolExecutor(max_workers=min(workers, len(names)), thread_name_prefix="detect") as ex:
        # largest first: the threads then finish closer together; results and errors in bundle order
        by_size = {n: ex.submit(one, n) for n in sorted(names, key=lambda n: -_raw_size(images, n))}
        futures = [(n, by_size[n]) for n in names]
        try:
            for k, (n, f) in enumerate(futures):
                if report:
                    report(k / len(names), f"decoding and detecting {n}")
                out[n] = f.result()
        except BaseException:
            for _, f in futures:
                f.cancel()
            raise
    return out


def _raw_size(images: "ImageSource", name: str) -> int:
    """Bytes of an image (0 when it cannot be read: its thread raises the error)."""
    try:
        return len(images.raw(name))
    except Exception:
        return 0


def _file_size(folder: str | Path, name: str) -> int:
    try:
        return os.stat(Path(folder) / name).st_size
    except (OSError, ValueError):
        return 0


def raw_image_names(doc: dict) -> list[str]:
    """Image names of a raw ``session.json`` document in the order of ``Bundle.image_names``
    (chain images, captures, nest stereo images, evaluation shot images), without duplicates."""
    names = [c["image"] for c in doc.get("chain") or []] + [c["image"] for c in doc.get("captures") or []]
    ns = doc.get("nest_stereo")
    if ns:
        names += [i["image"] for i in ns.get("images") or []]
    ev = doc.get("evaluation")
    if ev:
        names += [s["image"] for s in ev.get("shots") or [] if s.get("image")]
    if not all(isinstance(n, str) for n in names):
        raise TypeError("image names must be strings")
    return list(dict.fromkeys(names))


class EarlyDetection:
    """Decode and detect the images of a bundle folder in background threads, from the plates
    and image names of its raw ``session.json``, while the caller validates the bundle.

    Each image is read, decoded once, searched for every plate (as :func:`detect_images` does,
    with at most ``max_decoded`` decoded images alive) and its SHA-256 taken. An image that fails
    (missing, unreadable) is simply left out: the run reads it again and names the error.
    :meth:`cancel` (an invalid bundle) stops the threads after the step they are in (a decode or
    a detection); they are not daemons, so the process never ends while OpenCV runs in them.

    Use :meth:`start` (None when the bundle is not a folder or its raw document lacks what is
    needed), then :meth:`take` with the validated plates.
    """

    def __init__(self, folder: str | Path, plates: dict[str, BoardGeometry], names: Sequence[str],
                 workers: int | None = None, max_decoded: int = MAX_DECODED):
        self.plates = plates
        self.names = list(names)
        self._fetch = folder_fetch(folder)
        self._slots = threading.BoundedSemaphore(max(1, int(max_decoded)))
        self._stop = threading.Event()
        self._todo: queue.SimpleQueue = queue.SimpleQueue()
        self._futures: dict[str, Future] = {n: Future() for n in self.names}
        for n in sorted(self.names, key=lambda n: -_file_size(folder, n)):  # largest first
            self._todo.put(n)
        workers = default_workers() if workers is None else max(1, int(workers))
        for k in range(min(workers, len(self.names))):
            threading.Thread(target=self._work, name=f"early-detect-{k}").start()

    @classmethod
    def start(cls, bundle: str | Path, workers: int | None = None) -> "EarlyDetection | None":
        """Start on a bundle folder, or None (a zip, no readable session.json, malformed plates or
        image names: the run then detects after validation, as usual)."""
        import json  # deferred: only when a run starts

        folder = Path(bundle)
        try:
            doc = json.loads((folder / "session.json").read_bytes())
            plates = {str(k): BoardGeometry.from_json(v) for k, v in doc["plates"].items()}
            names = raw_image_names(doc)
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None
        if not names or not plates:
            return None
        return cls(folder, plates, names, workers)

    def _work(self) -> None:
        while not self._stop.is_set():
            try:
                name = self._todo.get_nowait()
            except queue.Empty:
                return
            fut = self._futures[name]
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                data = self._fetch(name)
                with self._slots:  # the decoded image lives only inside this block
                    img = decode_image(data, name)
                    if self._stop.is_set():
                        raise RuntimeError("cancelled")
                    found = detect_plates(img, self.plates)
                    size = (int(img.shape[1]), int(img.shape[0]))
                    del img
                fut.set_result((data, sha256(data), found, size))
            except Exception as e:  # left for the run to raise with its own message
                fut.set_exception(e)

    def cancel(self) -> None:
        """Start no further step: the threads end after the decode or detection they are in."""
        self._stop.set()
        for f in self._futures.values():
            f.cancel()

    def take(self, plates: Mapping[str, object], images: "ImageSource"
             ) -> tuple[dict[str, dict[str, PlateDetection]], dict[str, tuple[int, int]]]:
        """Wait for the images and return (detections, sizes) of those that succeeded.

        The detections are returned only if ``plates`` (the validated plate specs) define the
        same boards as the raw document did; otherwise nothing is (the run detects again). The
        bytes and digests read are handed to ``images`` either way, so nothing is read twice.

        Returns
        -------
        (image name -> (plate name -> PlateDetection), image name -> (width, height) [px]).
        """
        same = set(plates) == set(self.plates) and all(
            BoardGeometry.of(plates[k]) == self.plates[k] for k in plates)
        if not same:
            self.cancel()
        dets: dict[str, dict[str, PlateDetection]] = {}
        sizes: dict[str, tuple[int, int]] = {}
        for name, fut in self._futures.items():
            if fut.cancelled():
                continue
            try:
                data, digest, found, size = fut.result()
            except Exception:
                continue
            images.keep(name, data, digest)
            if same:
                dets[name], sizes[name] = found, size
        return dets, sizes
