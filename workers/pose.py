"""The pose worker: takes robot frames from the ``pose`` stream, estimates every tag's and site marker's pose
(``app.vision.pipeline.FramePoseEstimator``), stores the ``FrameResult`` exactly once, then sends the result
down the robot's stream and to the dashboards, and only then acknowledges the frame.

If the worker dies between taking and acknowledging a frame, another worker reclaims it after
``frame_redeliver_after_s``; the unique ``(robot_id, frame_seq, kind)`` turns a second store into nothing.
Estimation runs off the event loop, in ``pose_processes`` estimator processes (so that, in the embedded
mode, tag detection does not hold the API process's interpreter), or on one thread when that is 0
(``workers.frames``, shared with the detect worker). A worker keeps two frames in flight per estimator, so
the estimator is not idle while a result is stored. Each estimator keeps one ``AdaptiveDecimation`` per
robot: a robot's frames are searched for tags as coarsely as the tags it saw allow, and every
``pose_full_detect_every``-th frame at the base decimation; each tag a decimated search found is found again
at full resolution on a crop around it (its pose as precise as a full-resolution search makes it), and a
second look at full resolution around small dark blobs gives far tags (about 20 px) poses too.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import socket
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import select

from app.core.context import ServiceContext
from app.core.problems import InputError
from app.core.transport import QueuedFrame
from app.robots.pose_results import pose_result_body
from app.sites.models import SurveyedMarker
from app.vision import building
from app.vision.bundles import TagBundle
from app.vision.camera import Camera
from app.vision.decimation import AdaptiveDecimation
from app.vision.pipeline import FramePoseEstimator
from workers.frames import FrameWorker, insert_frame_result

log = logging.getLogger(__name__)

MARKERS_REFRESH_S = 30.0
STREAM = "pose"
# A robot's frames are searched at decimate 4 (or coarser), each tag found is found again at decimate 1 on a
# crop around it (its corners as precise as a search at decimate 1 makes them), and the small dark blobs the
# search did not explain are looked at again at decimate 1. Unpinpointed, decimate 3 placed a block marker's
# 56 mm tags 5 mm off in depth (tests/e2e/test_assembly_stream.py; decimate 2: within 3 mm). On unrelated hard
# frames (bench/load.py --scene hard) this costs about half of decimate 2 with the second look, for as many tags.
STREAM_DECIMATE = 4.0
# Where the queue keeps only a robot's newest frame, a frame first taken that has waited this long since the API
# received it (in the queue, or behind another frame for an estimator) while a newer frame of its robot is held
# here is answered as dropped when its estimate would begin: its result would come later than a robot's 150 ms,
# estimating it would make every frame behind it later too, and the robot gets the newer frame's result instead
# (newest wins, as in the queue).
STALE_AFTER_S = 0.1


@dataclass(frozen=True)
class EstimateJob:
    """Everything the estimator needs for one frame, picklable for an estimator process."""

    robot_id: int
    full_detect_every: int
    camera: dict[str, Any]  # camera JSON
    tag_size_m: float
    bundles: tuple[dict[str, Any], ...]  # the site's marker bundles (bundle JSON)
    T_base_camera: list[Any] | None
    surveyed: tuple[tuple[str, list[Any], float], ...]  # (bundle name, T_building_marker, survey sigma m)
    captured_at_s: float
    image: bytes
    stale_at_s: float | None = None  # UNIX seconds after which the frame is not estimated (None: always is)


# A site's marker bundles (JSON) and, per bundle, (name, T_building_marker, survey sigma in metres).
SiteMarkers = tuple[tuple[dict[str, Any], ...], tuple[tuple[str, list[Any], float], ...]]

# Per estimator process (or thread): one estimator per configuration, one decimation policy per robot camera.
_estimators: dict[str, FramePoseEstimator] = {}
_decimations: dict[tuple[str, int], AdaptiveDecimation] = {}


def stream_estimator(camera: Camera, tag_size_m: float, bundles: list[TagBundle]) -> FramePoseEstimator:
    """The estimator a robot's frames go through: searched at ``STREAM_DECIMATE``, tags pinpointed, far small
    tags looked for again."""
    return FramePoseEstimator(camera, tag_size_m, bundles, decimate=STREAM_DECIMATE, second_look=True, pinpoint=True)


def estimate(job: EstimateJob) -> dict[str, Any]:
    """``{"stale": True}`` for a frame past its ``stale_at_s``, else its ``result_body``."""
    if job.stale_at_s is not None and time.time() > job.stale_at_s:
        return {"stale": True}
    return result_body(job)


def result_body(job: EstimateJob) -> dict[str, Any]:
    """The frame's result body, or ``{"error": message}`` for an image that cannot be used."""
    key = json.dumps([job.camera, job.tag_size_m, job.bundles], sort_keys=True)
    try:
        if key not in _estimators:
            bundles = [TagBundle.from_json(b) for b in job.bundles]
            camera = Camera.from_json(job.camera)
            _estimators[key] = stream_estimator(camera, job.tag_size_m, bundles)
        estimator = _estimators[key]
        decimation = _decimations.get((key, job.robot_id))
        if decimation is None or decimation.full_every != job.full_detect_every:
            decimation = AdaptiveDecimation(estimator.detector.decimate, full_every=job.full_detect_every)
            _decimations[key, job.robot_id] = decimation
        poses = estimator.process(job.image, decimation)
    except InputError as exc:
        return {"error": str(exc)}
    T_base_camera = None if job.T_base_camera is None else np.asarray(job.T_base_camera, dtype=float)
    surveyed = [building.SurveyedMarker(name, np.asarray(T, dtype=float), sigma_m) for name, T, sigma_m in job.surveyed]
    return pose_result_body(poses, T_base_camera, surveyed, job.captured_at_s)


def warm_up() -> None:
    """Nothing: calling it in an estimator process imports this module and so the detector's libraries,
    which would otherwise hold the first frame for a second or two."""


class PoseWorker(FrameWorker):
    stream = STREAM

    def __init__(self, ctx: ServiceContext, consumer: str) -> None:
        super().__init__(ctx, consumer, ctx.settings.pose_processes, warm_up)
        self._markers: dict[int, tuple[float, SiteMarkers]] = {}
        self._stale_at_s: dict[str, float] = {}  # by delivery: frames taken for the first time

    async def attempt(self, frame: QueuedFrame, redelivered: bool) -> None:
        """Handle the frame once. Where the queue keeps only a robot's newest frame (``frame_queue_per_robot``
        1, the default), a first delivery still waiting for an estimator ``STALE_AFTER_S`` after the API received
        it may be answered as dropped (``handle``); a redelivered one, or one of a deeper queue, is estimated."""
        if not redelivered and self.ctx.settings.frame_queue_per_robot == 1:
            self._stale_at_s[frame.delivery] = float(frame.meta["received_at_s"]) + STALE_AFTER_S
        try:
            await super().attempt(frame, redelivered)
        finally:
            self._stale_at_s.pop(frame.delivery, None)

    async def site_markers(self, site_id: int) -> SiteMarkers:
        """The site's surveyed marker bundles (JSON) and each one's survey (cached a while)."""
        loaded_at, markers = self._markers.get(site_id, (0.0, ((), ())))
        if time.monotonic() - loaded_at > MARKERS_REFRESH_S:
            async with self.ctx.sessionmaker() as session:
                rows = list(await session.scalars(select(SurveyedMarker).where(SurveyedMarker.site_id == site_id)))
            bundles, surveyed = [], []
            for row in rows:
                try:
                    bundle = TagBundle.from_json(row.bundle)
                except InputError:
                    log.warning("surveyed marker %s has an invalid bundle", row.id)
                    continue
                bundles.append(bundle.to_json())
                surveyed.append((bundle.name, row.T_building_marker, row.position_sigma_m))
            markers = (tuple(bundles), tuple(surveyed))
            self._markers[site_id] = (time.monotonic(), markers)
        return markers

    async def handle(self, frame: QueuedFrame) -> None:
        """Estimate, store once, publish, acknowledge. A frame that cannot be decoded is answered with an
        error and acknowledged; a stale one (``STALE_AFTER_S``) is acknowledged unestimated, counted as ``stale``,
        when a newer frame of its robot is held here, else estimated all the same; a store that fails (database
        away) leaves it unacknowledged for redelivery."""
        meta = frame.meta
        bundles, surveyed = await self.site_markers(int(meta["site_id"]))
        job = EstimateJob(
            robot_id=frame.robot_id,
            full_detect_every=self.ctx.settings.pose_full_detect_every,
            camera={k: meta["camera"][k] for k in ("K", "dist", "width", "height")},
            tag_size_m=float(meta["tag_size_m"]),
            bundles=bundles,
            T_base_camera=meta["header"].get("T_base_camera") or meta["camera"].get("T_base_camera"),
            surveyed=surveyed,
            captured_at_s=float(meta["captured_at_s"]),
            image=frame.image,
            stale_at_s=self._stale_at_s.get(frame.delivery),
        )
        body = await asyncio.get_running_loop().run_in_executor(self.pool, estimate, job)
        if body.get("stale"):
            if self.superseded(frame):
                await self.done(frame, "stale")
                return
            body = await asyncio.get_running_loop().run_in_executor(self.pool, result_body, job)
        if "error" in body:
            await self.reject_image(frame, body["error"])
            return
        await self.store_and_publish(
            frame, lambda session: insert_frame_result(session, frame, body, self.frame_path(frame)), body
        )

    def superseded(self, frame: QueuedFrame) -> bool:
        """Whether this worker holds a newer frame of the frame's robot (whose result the robot will get)."""
        return any(held.robot_id == frame.robot_id and held.seq > frame.seq for held in self.held.values())

    def event(self, frame: QueuedFrame, body: dict[str, Any]) -> dict[str, Any]:
        return {"type": "tag_poses", "robot_id": frame.robot_id, "seq": frame.seq, "body": body}

    def frame_path(self, frame: QueuedFrame) -> str | None:
        """Keeps the frame as evidence while an inspection mission runs; its path, or None."""
        if frame.meta.get("mission_id") is None:
            return None
        extension = "jpg" if frame.meta["image_format"] == "jpeg" else "png"
        path = self.ctx.settings.data_dir / "frames" / f"robot-{frame.robot_id}" / f"{frame.seq}.{extension}"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(frame.image)
        return str(path)


async def run(ctx: ServiceContext) -> None:
    await PoseWorker(ctx, consumer=f"{socket.gethostname()}:{os.getpid()}:pose").run()
