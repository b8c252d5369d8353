"""Finding tag36h11 tags in grey frames with pupil-apriltags, in the whole frame or near a guess.

Two conventions are fixed here, once, for the whole toolkit:

* pixel coordinates have pixel centres at integers (OpenCV's convention); pupil-apriltags puts
  them at +0.5 (docs/field-notes.md, overhead camera), so 0.5 px is subtracted from its centres and corners;
* corners are returned in the tag image's TL, TR, BR, BL order (OpenCV's ArUco order, and
  :func:`tracking.calibration_files.tag_corners_m`'s); pupil-apriltags gives them as ``[TR, TL, BL, BR]``
  of that, i.e. ``opencv[[1, 0, 3, 2]]``. The tag's +x (the robot's forward when the tag is
  mounted with its image's columns along the robot's x) runs from the TL-BL edge to the TR-BR
  edge.

:class:`RegionTracker` keeps up with a live 720p feed by looking for one tag in a window around
its last detection (decimation 1, a few milliseconds), and only searches the whole frame when
the tag was lost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pupil_apriltags

#: pupil-apriltags' corner order mapped to TL, TR, BR, BL (the permutation is its own inverse).
_PUPIL_TO_TLTRBRBL = [1, 0, 3, 2]
#: pupil-apriltags' pixel-centre offset.
PUPIL_OFFSET_PX = 0.5
#: Smallest search window. pupil-apriltags 1.0.4 (libapriltag 3.1) writes past a heap buffer
#: in ``do_gradient_clusters`` on very small images (valgrind: 24 x 24 px crops; crashes seen
#: with 60 x 60), which later aborts the process; windows of 160 px showed no invalid write.
MIN_WINDOW_PX = 160


@dataclass(frozen=True)
class TagDetection:
    """One tag seen in a frame: corners (4, 2) in TL, TR, BR, BL order, pixel centres at integers."""

    tag_id: int
    corners_px: np.ndarray
    decision_margin: float

    @property
    def centre_px(self) -> np.ndarray:
        return self.corners_px.mean(axis=0)

    @property
    def size_px(self) -> float:
        """Mean edge length of the tag's black square in pixels."""
        c = self.corners_px
        return float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))


class _Detector(pupil_apriltags.Detector):
    """pupil-apriltags' detector, destroyed in the right order.

    pupil-apriltags 1.0.4 frees the tag family before the detector, and destroying the detector
    then writes into the freed family (``quick_decode_uninit``; valgrind shows the invalid
    write on every destruction), which can abort the process later. Detaching the families
    first, while they are alive, makes the detector's own clean-up a no-op.
    """

    def __del__(self) -> None:
        if getattr(self, "tag_detector_ptr", None) is not None:
            self.libc.apriltag_detector_clear_families.restype = None
            self.libc.apriltag_detector_clear_families(self.tag_detector_ptr)
        super().__del__()


def make_detector(*, decimate: float = 1.0, threads: int = 2) -> pupil_apriltags.Detector:
    """A tag36h11 detector; ``decimate`` > 1 is faster on big frames but loses small tags."""
    return _Detector(
        families="tag36h11", nthreads=threads, quad_decimate=decimate, refine_edges=True, decode_sharpening=0.25
    )


def detect_tags(
    gray: np.ndarray,
    detector: pupil_apriltags.Detector,
    *,
    region: tuple[int, int, int, int] | None = None,
    min_margin: float = 20.0,
) -> list[TagDetection]:
    """All tags found in ``gray`` (uint8), or in ``region`` = (x0, y0, x1, y1) of it.

    Detections with a decision margin below ``min_margin`` are dropped (weak decodes are where
    false positives come from).
    """
    x0 = y0 = 0
    image = gray
    if region is not None:
        x0, y0, x1, y1 = region
        image = np.ascontiguousarray(gray[y0:y1, x0:x1])
    found = []
    for d in detector.detect(image):
        if d.decision_margin < min_margin or d.hamming > 0:
            continue
        corners = np.asarray(d.corners, dtype=np.float64)[_PUPIL_TO_TLTRBRBL] - PUPIL_OFFSET_PX + (x0, y0)
        found.append(TagDetection(int(d.tag_id), corners, float(d.decision_margin)))
    return found


class RegionTracker:
    """Follows one tag from frame to frame, searching near its last place first.

    While the tag is lost (hidden by an arm, a hand, the robot itself) it is searched in a window
    around where it was last seen that grows with every frame it stays lost, and in the whole
    frame only every ``full_every``-th lost frame: a hidden tag usually comes back near where it
    went, and a whole-frame search costs 4-10 times a window's (docs/tracking.md), so a 30 fps
    run does not fall behind while the tag is hidden; a tag that comes back elsewhere is found
    within ``full_every`` frames.

    Args:
        tag_id: the tag to follow.
        window_tag_sizes: half-size of the search window in multiples of the tag's size in pixels.
        full_decimate: decimation for whole-frame searches (2 is about twice as fast as 1 on
            720p and still finds a 20 px tag most of the time; 1 is tried next if it fails).
        threads: detector threads.
        full_every: while lost, the whole frame is searched on every this many frames (1: on
            every frame, the behaviour before 2026-12-24).
    """

    def __init__(
        self,
        tag_id: int,
        *,
        window_tag_sizes: float = 2.5,
        full_decimate: float = 2.0,
        threads: int = 2,
        full_every: int = 4,
    ):
        self.tag_id = tag_id
        self.window_tag_sizes = window_tag_sizes
        self.full_every = full_every
        self.near = make_detector(decimate=1.0, threads=1)
        self.wide = make_detector(decimate=full_decimate, threads=threads)
        self.full = [make_detector(decimate=full_decimate, threads=threads)]
        if full_decimate != 1.0:
            self.full.append(make_detector(decimate=1.0, threads=threads))
        self.last: TagDetection | None = None
        self.seen: TagDetection | None = None  # the last detection, kept while the tag is lost
        self.lost = 0  # frames since it was last seen
        self.full_searches = 0
        self.region_searches = 0

    def reset(self) -> None:
        self.last = self.seen = None
        self.lost = 0

    def _lost_region(self, shape: tuple[int, ...]) -> tuple[int, int, int, int] | None:
        """The window around where the lost tag was last seen, a quarter wider for every frame
        lost, up to a quarter of the frame's area (None: nothing seen yet)."""
        if self.seen is None:
            return None
        cx, cy = self.seen.centre_px
        h, w = shape[:2]
        half = max(self.window_tag_sizes * self.seen.size_px, MIN_WINDOW_PX / 2) * (1 + 0.25 * self.lost)
        half = min(half, 0.25 * (w * h) ** 0.5)
        x0, y0 = max(int(cx - half), 0), max(int(cy - half), 0)
        return x0, y0, min(int(cx + half) + 1, w), min(int(cy + half) + 1, h)

    def _pick(self, found: list[TagDetection]) -> TagDetection | None:
        mine = [d for d in found if d.tag_id == self.tag_id]
        return max(mine, key=lambda d: d.decision_margin) if mine else None

    def region(self, shape: tuple[int, ...]) -> tuple[int, int, int, int] | None:
        """The window searched first in the next frame, or None when the whole frame will be."""
        if self.last is None:
            return None
        cx, cy = self.last.centre_px
        half = max(self.window_tag_sizes * self.last.size_px, MIN_WINDOW_PX / 2)
        h, w = shape[:2]
        x0, y0 = max(int(cx - half), 0), max(int(cy - half), 0)
        x1, y1 = min(int(cx + half) + 1, w), min(int(cy + half) + 1, h)
        return (x0, y0, x1, y1) if x1 - x0 >= MIN_WINDOW_PX / 2 and y1 - y0 >= MIN_WINDOW_PX / 2 else None

    @staticmethod
    def _well_inside(hit: TagDetection, region: tuple[int, int, int, int], shape: tuple[int, ...]) -> bool:
        margin = 0.5 * hit.size_px
        x0, y0, x1, y1 = region
        h, w = shape[:2]
        lo = hit.corners_px.min(axis=0)
        hi = hit.corners_px.max(axis=0)
        return bool(
            (lo[0] - x0 >= margin or x0 == 0)
            and (lo[1] - y0 >= margin or y0 == 0)
            and (x1 - hi[0] >= margin or x1 == w)
            and (y1 - hi[1] >= margin or y1 == h)
        )

    def update(self, gray: np.ndarray, *, search_full: bool = True) -> TagDetection | None:
        """The tag in this frame, or None. ``search_full=False`` skips whole-frame searches."""
        region = self.region(gray.shape)
        hit = None
        if region is not None:
            self.region_searches += 1
            hit = self._pick(detect_tags(gray, self.near, region=region))
            if hit is not None and not self._well_inside(hit, region, gray.shape):
                # Found at the window's edge: its white border may be cut off, which biases the
                # edge fit. Look again in a window centred on it.
                self.last = hit
                self.region_searches += 1
                hit = self._pick(detect_tags(gray, self.near, region=self.region(gray.shape)))
        if hit is None and self.last is None and search_full:  # lost before this frame
            wide = self._lost_region(gray.shape)
            if wide is not None:
                self.region_searches += 1
                small = (wide[2] - wide[0]) * (wide[3] - wide[1]) <= 4 * MIN_WINDOW_PX**2
                hit = self._pick(detect_tags(gray, self.near if small else self.wide, region=wide))
        full_now = self.seen is None or self.lost % self.full_every == self.full_every - 1
        if hit is None and search_full and (full_now or self.last is not None):
            for detector in self.full:
                self.full_searches += 1
                hit = self._pick(detect_tags(gray, detector))
                if hit is not None:
                    break
        self.last = hit
        if hit is not None:
            self.seen, self.lost = hit, 0
        elif self.seen is not None:
            self.lost += 1
        return hit
