"""The intrinsic calibration job: images uploaded through the API in, the camera's K and distortion out.

Parameters: ``camera_id``, ``method`` (``rig`` | ``planar``), ``rig`` (bundle JSON) and ``images``
(``[{"name", "data_base64"}]``, JPEG or PNG). Progress: 0.8 over the images' detection, then the
adjustment. The result (the ``insitu calibrate intrinsics`` report) is stored on the camera's row.
"""

from __future__ import annotations

import base64
from typing import Any

from sqlalchemy.ext.asyncio import AsyncSession

from app.core.problems import InputError
from app.jobs.kinds import JobKind, Progress, register_job_kind
from app.jobs.models import Job
from app.vision.bundles import TagBundle
from app.vision.calibration import calibrate_planar, calibrate_rig, find_correspondences
from app.vision.models import CameraRecord
from app.vision.pipeline import decode_gray
from app.vision.tags import TagDetector

CALIBRATE_INTRINSICS = "vision.calibrate_intrinsics"


def run_intrinsics(params: dict[str, Any], progress: Progress) -> dict[str, Any]:
    """Detect the rig in every image, then calibrate (CPU work, no database)."""
    rig = TagBundle.from_json(params["rig"])
    detector = TagDetector()
    images = params["images"]
    views, size = [], None
    for i, image in enumerate(images):
        gray = decode_gray(base64.b64decode(image["data_base64"]))
        if size is not None and gray.shape != size:
            raise InputError.at("Cannot calibrate", "the images are not all the same size", "images", i)
        size = gray.shape
        views.append(find_correspondences(gray, rig, detector, image["name"]))
        progress(0.8 * (i + 1) / len(images))
    calibrate = calibrate_planar if params.get("method") == "planar" else calibrate_rig
    height, width = size or (0, 0)
    report = calibrate(views, width, height).to_json()
    return {"camera_id": params["camera_id"], "width": width, "height": height, **report}


async def store_intrinsics(session: AsyncSession, job: Job, result: dict[str, Any]) -> None:
    """The calibrated intrinsics replace the camera's (a camera deleted meanwhile is left alone)."""
    camera = await session.get(CameraRecord, result["camera_id"])
    if camera is None:
        return
    camera.K, camera.dist = result["K"], result["dist"]
    camera.width, camera.height = result["width"], result["height"]
    camera.intrinsics_report = {k: result[k] for k in ("rms_px", "std", "images_used")} | {"job_id": job.id}


register_job_kind(JobKind(CALIBRATE_INTRINSICS, run_intrinsics, store_intrinsics))
