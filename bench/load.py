"""Load benchmark: simulated robots streaming 1280 x 960 JPEG frames with tags in view, dashboards polling.

    insitu bench load --robots 3 --fps 10 --seconds 300 --dashboards 50 --json
    insitu bench load --scene hard --robots 3 --fps 10 --seconds 60 --json

``--scene wall`` (the default) streams the six-tag wall from viewpoints close to each other
(``sim.robot_client.tag_wall_frames``); ``--scene hard`` streams unrelated frames as a new user's robots
send them (``hard_frames``: six 160 mm tags 0.8 to 6 m away, the far ones about 20 px across, noise, blur,
a distorting lens). Every robot's frames are rendered (seeded) before the server starts.

Without ``--url`` it starts ``insitu serve --embedded`` (API and pose worker in one process, its tag
estimator in a child process, SQLite) on a loopback port in a scratch data directory, and measures that
process's resident memory and the CPU time of it and its children; with ``--url``
(and ``--admin-token``) it loads a running deployment. Robots send at ``fps`` each through the real
protocol (``sim.robot_client``); each dashboard polls the live board (``GET /api/v1/live``) once a second.
Before the load, on the same frames and one thread, the raw tag detector runs alone (JPEG decode and
AprilTag 3 at decimate 2 on every whole frame), then the pose worker's estimator alone (JPEG decode, the
stream's adaptive decimation from ``workers.pose.STREAM_DECIMATE`` with each tag pinpointed at full
resolution, the second look for small tags, the poses), so the pipeline's frames
per second can be compared with each.

Prints ``{"frames_sent", "frames_processed", "frames_dropped" (by the queue, a newer frame having arrived, and
by the pose worker, stale: ``frames_stale``), "latency_ms": {"p50", "p95", "p99"},
"dashboard_p99_ms", "rss_mb_start", "rss_mb_end"}`` plus ``pipeline_fps``, ``detector_fps``,
``estimator_alone_fps``, CPU milliseconds per processed frame (API, estimator) and of the two baselines,
``dashboard_server_p99_ms`` (the upper edge of the API's own latency histogram bucket holding the p99,
from ``/metrics``) and ``rss_mb_samples`` (one every ten seconds). Dashboards poll from a process of their own.
"""

from __future__ import annotations

import asyncio
import contextlib
import multiprocessing
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import IO, Any

import cv2
import httpx
import numpy as np
import psutil
import uvloop

from app.core.server_thread import free_port
from app.core.settings import Settings
from app.geometry.transforms import make_T
from app.vision.camera import Camera
from app.vision.decimation import AdaptiveDecimation
from app.vision.pipeline import decode_gray
from app.vision.tags import DEFAULT_DECIMATE, TagDetector, tag_corners
from sim.fiducials import plain_quad, tag_quad
from sim.render import Imaging, Renderer, Scene
from sim.robot_client import WALL_TAG_SIZE_M, RobotClient, tag_wall_frames
from workers.pose import STREAM_DECIMATE, stream_estimator

CAMERA = Camera.from_intrinsics(1000.0, 1000.0, 640.0, 480.0, 1280, 960)
# The hard scene's camera: a wide lens with barrel distortion, as a new user's robot has.
HARD_CAMERA = Camera.from_intrinsics(1000.0, 995.0, 652.0, 471.0, 1280, 960, dist=(-0.21, 0.06, 0.0008, -0.0006, 0.0))
SCENES = ("wall", "hard")
HARD_CELLS = (3, 2)  # one tag in each cell of a 3 x 2 grid of the image, none overlapping another
HARD_RANGE_M = (0.8, 6.0)
HARD_MAX_TILT_DEG = 60.0
FRAMES_PER_ROBOT = 12
DASHBOARD_PERIOD_S = 1.0
RSS_PERIOD_S = 10.0


def _hard_frame(renderer: Renderer, rng: np.random.Generator, seed: int, jpeg_quality: int) -> bytes:
    """One frame of the hard scene: up to six 160 mm tags (any ids) 0.8 to 6 m away (about 25 to 200 px
    across, tilted up to 60 degrees, so the far ones are 13 to 27 px on their short side) in front of a lit
    wall, with random exposure, vignetting, defocus and motion blur, and sensor noise."""
    camera = renderer.camera
    columns, rows = HARD_CELLS
    cell_w, cell_h = camera.width / columns, camera.height / rows
    quads = []
    for cell, tag_id in enumerate(rng.choice(587, columns * rows, replace=False)):
        x0, y0 = (cell % columns) * cell_w, (cell // columns) * cell_h
        for _ in range(50):
            z = rng.uniform(*HARD_RANGE_M)
            u, v = x0 + cell_w * rng.uniform(0.3, 0.7), y0 + cell_h * rng.uniform(0.3, 0.7)
            tilt = rng.uniform(0, np.radians(HARD_MAX_TILT_DEG)) * np.array([*_unit(rng.uniform(0, 2 * np.pi)), 0.0])
            R = cv2.Rodrigues(tilt)[0] @ cv2.Rodrigues(np.array([0.0, 0.0, rng.uniform(0, 2 * np.pi)]))[0]
            T = make_T(R, z * np.array([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0]))
            printed = camera.project((R @ (tag_corners(WALL_TAG_SIZE_M) * 1.25).T).T + T[:3, 3])
            if np.all((printed > (x0 + 4, y0 + 4)) & (printed < (x0 + cell_w - 4, y0 + cell_h - 4))):
                quad = tag_quad(int(tag_id), WALL_TAG_SIZE_M, T, gain=rng.uniform(0.6, 1.2))
                quad.gradient = (rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4))
                quads.append(quad)
                break
    wall = plain_quad(np.array([[-9, -7, 8.0], [9, -7, 8.0], [9, 7, 8.0], [-9, 7, 8.0]]), int(rng.integers(60, 180)))
    wall.gradient = (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5))
    imaging = Imaging.varied(rng)
    gray = renderer.render(Scene([wall, *quads], 100), np.eye(4), imaging, seed=seed)
    ok, jpeg = cv2.imencode(".jpg", gray, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    assert ok
    return jpeg.tobytes()


def _unit(angle: float) -> tuple[float, float]:
    return float(np.cos(angle)), float(np.sin(angle))


def hard_frames(count: int, seed: int = 0, jpeg_quality: int = 90) -> list[bytes]:
    """``count`` unrelated JPEG frames of the hard scene (``_hard_frame``) through ``HARD_CAMERA``, seeded."""
    rng, renderer = np.random.default_rng(seed), Renderer(HARD_CAMERA)
    return [_hard_frame(renderer, rng, seed * 1000 + k, jpeg_quality) for k in range(count)]


def scene_frames(scene: str, count: int, seed: int) -> tuple[Camera, list[bytes]]:
    """A robot's ``count`` frames of ``scene`` and their camera: ``wall``, the six-tag wall from close
    viewpoints (``sim.robot_client.tag_wall_frames``), or ``hard`` (``hard_frames``)."""
    if scene == "hard":
        return HARD_CAMERA, hard_frames(count, seed)
    return CAMERA, [jpeg for jpeg, _ in tag_wall_frames(CAMERA, count, seed=seed)]


@dataclass
class Target:
    url: str
    admin_token: str
    pid: int | None  # the server process whose memory is sampled, when we started it


def _percentile_ms(values_s: list[float], q: float) -> float | None:
    return round(float(np.percentile(values_s, q)) * 1e3, 2) if values_s else None


def _wait_for_workers(url: str, timeout_s: float = 120.0) -> None:
    """Until the server is ready and its pose and detect workers have started their model processes (their
    start-up, seconds of both cores, is not part of the load)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(url + "/readyz", timeout=1).status_code == 200:
                metrics = httpx.get(url + "/metrics", timeout=1).text
                ready = re.findall(r'^insitu_frame_worker_ready\{stream="(\w+)"\} (\S+)$', metrics, re.M)
                if {stream for stream, n in ready if float(n) >= 1} >= {"pose", "detect"}:
                    return
        time.sleep(0.1)
    raise RuntimeError("the embedded server's frame workers did not start")


@contextlib.contextmanager
def embedded_server(log: IO[str] | None = None) -> Iterator[Target]:
    """``insitu serve --embedded`` on a free loopback port in a scratch data directory; its log (stderr) goes
    to ``log`` when given."""
    with tempfile.TemporaryDirectory(prefix="insitu-bench-") as data_dir:
        env = {**os.environ, "INSITU_DATA_DIR": data_dir, "INSITU_DATABASE_URL": "", "INSITU_BROKER_URL": "memory://"}
        env["INSITU_LOG_LEVEL"] = "WARNING"
        subprocess.run([sys.executable, "-m", "app.cli", "db", "upgrade"], env=env, check=True, capture_output=True)
        port = free_port()
        process = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--embedded", "--port", str(port)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL if log is None else log,
            text=True,
        )
        try:
            admin = None
            assert process.stdout is not None
            for line in process.stdout:
                if match := re.search(r"admin token (\S+)", line):
                    admin = match.group(1)
                    break
            if admin is None:
                raise RuntimeError("the embedded server did not start")
            url = f"http://127.0.0.1:{port}"
            _wait_for_workers(url)
            yield Target(url, admin, process.pid)
        finally:
            process.terminate()
            process.wait(10)


async def _make_robots(http: httpx.AsyncClient, count: int) -> tuple[list[tuple[int, str]], str]:
    """A site, ``count`` robots with their tokens, and a viewer token."""
    stamp = f"{time.time():.0f}-{os.getpid()}"
    site = (await http.post("/api/v1/sites", json={"name": f"load {stamp}"})).raise_for_status().json()
    robots = []
    for i in range(count):
        body = {"site_id": site["id"], "name": f"load-{stamp}-{i}", "kind": "scout"}
        robot = (await http.post("/api/v1/robots", json=body)).raise_for_status().json()
        token = (await http.post("/api/v1/tokens", json={"role": "robot", "robot_id": robot["id"]})).json()["token"]
        robots.append((robot["id"], token))
    viewer = (await http.post("/api/v1/tokens", json={"role": "viewer"})).raise_for_status().json()["token"]
    return robots, viewer


async def _dashboard(
    url: str, token: str, until: float, latencies_s: list[float], errors: list[str], offset_s: float
) -> None:
    """Poll the live board once a second; a failed poll counts as an error (and its time as latency). The
    first poll, which opens the connection, is not counted: dashboards stay connected."""
    await asyncio.sleep(offset_s)
    async with httpx.AsyncClient(base_url=url, headers={"Authorization": f"Bearer {token}"}, timeout=10) as http:
        with contextlib.suppress(httpx.HTTPError):
            await http.get("/api/v1/live")
        while time.monotonic() < until:
            start = time.perf_counter()
            try:
                response = await http.get("/api/v1/live")
                if response.status_code != 200:
                    errors.append(str(response.status_code))
            except httpx.HTTPError as exc:
                errors.append(type(exc).__name__)
            latencies_s.append(time.perf_counter() - start)
            await asyncio.sleep(max(0.0, DASHBOARD_PERIOD_S - (time.perf_counter() - start)))


async def _robot(client: RobotClient, frames: list[bytes], fps: float, seconds: float, offset_s: float) -> None:
    """One robot's stream, started ``offset_s`` late: independent robots are not in step (the robots of a
    run start spread over one frame period, as the dashboards are spread over their second)."""
    await asyncio.sleep(offset_s)
    await client.stream(frames, fps, seconds)


def dashboards_process(url: str, token: str, dashboards: int, seconds: float) -> tuple[list[float], list[str]]:
    """``dashboards`` pollers for ``seconds``, in a process of their own so that the robots' sending does
    not delay them: their latencies (s) and errors."""

    async def poll() -> tuple[list[float], list[str]]:
        latencies_s: list[float] = []
        errors: list[str] = []
        until = time.monotonic() + seconds
        offsets = [i * DASHBOARD_PERIOD_S / dashboards for i in range(dashboards)]
        await asyncio.gather(*(_dashboard(url, token, until, latencies_s, errors, o) for o in offsets))
        return latencies_s, errors

    return uvloop.run(poll())


async def _sample_rss(pid: int | None, until: float, samples_mb: list[float]) -> None:
    if pid is None:
        return
    process = psutil.Process(pid)
    while True:
        samples_mb.append(round(process.memory_info().rss / 2**20, 1))
        remaining_s = until - time.monotonic()
        if remaining_s < 0.05:  # a shorter sleep may wake at once (millisecond timers) and sample again
            return
        await asyncio.sleep(min(RSS_PERIOD_S, remaining_s))


def _cpu_s(pid: int | None) -> dict[str, float]:
    """CPU seconds (user + system) so far of the server process and of its children (estimators)."""
    if pid is None:
        return {"api": 0.0, "children": 0.0}
    process = psutil.Process(pid)
    children = 0.0
    for child in process.children(recursive=True):
        with contextlib.suppress(psutil.Error):
            times = child.cpu_times()
            children += times.user + times.system
    times = process.cpu_times()
    return {"api": times.user + times.system, "children": children}


def _live_buckets(metrics_text: str) -> dict[float, float]:
    """The API's latency histogram of ``GET /api/v1/live``: bucket upper edge (s) -> cumulative count."""
    pattern = r'^insitu_http_request_duration_seconds_bucket\{le="([^"]+)",method="GET",route="/api/v1/live"\} (\S+)$'
    buckets = {float(le): float(n) for le, n in re.findall(pattern, metrics_text, re.M)}
    if not buckets:  # label order as prometheus_client writes it varies with its version
        pattern = (
            r'^insitu_http_request_duration_seconds_bucket\{method="GET",route="/api/v1/live",le="([^"]+)"\} (\S+)$'
        )
        buckets = {float(le): float(n) for le, n in re.findall(pattern, metrics_text, re.M)}
    return buckets


def _server_p99_ms(before: dict[float, float], after: dict[float, float]) -> float | None:
    counts = {le: after[le] - before.get(le, 0.0) for le in sorted(after)}
    total = counts.get(float("inf"), 0.0)
    if total <= 0:
        return None
    return next(le * 1e3 for le, n in counts.items() if n >= 0.99 * total)


def _dropped(metrics_text: str) -> int:
    """Pose frames dropped so far: from the queue (a newer one arrived) and by the worker (stale)."""
    match = re.search(r'^insitu_frames_dropped_total\{stream="pose"\} (\S+)$', metrics_text, re.M)
    return (int(float(match.group(1))) if match else 0) + _stale(metrics_text)


def _stale(metrics_text: str) -> int:
    """Pose frames the worker answered as dropped because they waited too long (``workers.pose.STALE_AFTER_S``)."""
    pattern = r'^insitu_frames_processed_total\{(?=[^}]*outcome="stale")(?=[^}]*stream="pose")[^}]*\} (\S+)$'
    match = re.search(pattern, metrics_text, re.M)
    return int(float(match.group(1))) if match else 0


def alone(process: Callable[[bytes], object], frames: list[bytes], seconds: float) -> tuple[float, float]:
    """``process`` alone on these frames, in turn, on one thread: frames per second, and CPU milliseconds per
    frame (which the machine's other load does not change)."""
    count, start, cpu_start = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - start < seconds:
        process(frames[count % len(frames)])
        count += 1
    return count / (time.perf_counter() - start), (time.process_time() - cpu_start) / count * 1e3


def raw_detector() -> Callable[[bytes], object]:
    """JPEG decode + AprilTag 3 at decimate 2 on every whole frame: the raw detector."""
    detector = TagDetector("apriltag", decimate=DEFAULT_DECIMATE, threads=1)
    return lambda jpeg: detector.detect(decode_gray(jpeg))


def pipeline_estimator(camera: Camera) -> Callable[[bytes], object]:
    """What the pose worker's estimator process does with one robot's frames: decode, detect with the
    robot's adaptive decimation, each tag pinpointed, the second look for small tags, poses."""
    estimator = stream_estimator(camera, WALL_TAG_SIZE_M, [])
    decimation = AdaptiveDecimation(STREAM_DECIMATE, full_every=Settings().pose_full_detect_every)
    return lambda jpeg: estimator.process(jpeg, decimation)


async def load(
    target: Target, camera: Camera, frame_sets: list[list[bytes]], fps: float, seconds: float, dashboards: int
) -> dict[str, Any]:
    """One robot per set of frames (through ``camera``), each streaming its frames in turn."""
    robots = len(frame_sets)
    async with httpx.AsyncClient(
        base_url=target.url, headers={"Authorization": f"Bearer {target.admin_token}"}
    ) as http:
        made, viewer = await _make_robots(http, robots)
        metrics_before = (await http.get("/metrics")).text
        dropped_before, stale_before = _dropped(metrics_before), _stale(metrics_before)
        live_before = _live_buckets(metrics_before)
    clients = [
        await RobotClient(target.url, robot_id, token, camera.to_json(), WALL_TAG_SIZE_M, max_unacked=64).start()
        for robot_id, token in made
    ]
    rss_mb: list[float] = []
    until = time.monotonic() + seconds
    sampling = asyncio.create_task(_sample_rss(target.pid, until, rss_mb))
    dashboard_s: list[float] = []
    dashboard_errors: list[str] = []
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        polling = (
            asyncio.get_running_loop().run_in_executor(
                pool, dashboards_process, target.url, viewer, dashboards, seconds
            )
            if dashboards
            else None
        )
        started, cpu_start = time.monotonic(), _cpu_s(target.pid)
        await asyncio.gather(
            *(
                _robot(client, frames, fps, seconds, offset_s=i / (fps * robots))
                for i, (client, frames) in enumerate(zip(clients, frame_sets, strict=True))
            )
        )
        await sampling
        if polling is not None:
            dashboard_s, dashboard_errors = await polling
    await asyncio.sleep(1.0)  # the last results in flight
    elapsed_s = time.monotonic() - started
    cpu = {name: spent - cpu_start[name] for name, spent in _cpu_s(target.pid).items()}
    for client in clients:
        await client.close()
    async with httpx.AsyncClient(base_url=target.url) as http:
        metrics_after = (await http.get("/metrics")).text
    dropped = _dropped(metrics_after) - dropped_before
    latencies_s = [r["latency_s"] for c in clients for r in c.record.results.values() if r["latency_s"] is not None]
    processed = sum(len(c.record.results) for c in clients)
    return {
        "frames_sent": sum(c.frames_sent for c in clients),
        "frames_processed": processed,
        "frames_dropped": dropped,
        "frames_stale": _stale(metrics_after) - stale_before,
        "latency_ms": {f"p{q}": _percentile_ms(latencies_s, q) for q in (50, 95, 99)},
        "dashboard_p99_ms": _percentile_ms(dashboard_s, 99),
        "dashboard_p50_p95_ms": [_percentile_ms(dashboard_s, 50), _percentile_ms(dashboard_s, 95)],
        "dashboard_server_p99_ms": _server_p99_ms(live_before, _live_buckets(metrics_after)),
        "dashboard_requests": len(dashboard_s),
        "dashboard_errors": len(dashboard_errors),
        "rss_mb_start": rss_mb[0] if rss_mb else None,
        "rss_mb_end": rss_mb[-1] if rss_mb else None,
        "rss_mb_samples": rss_mb,
        "pipeline_fps": round(processed / elapsed_s, 2),
        "api_cpu_ms_per_frame": round(cpu["api"] / max(processed, 1) * 1e3, 2) if target.pid else None,
        "estimator_cpu_ms_per_frame": round(cpu["children"] / max(processed, 1) * 1e3, 2) if target.pid else None,
        "seconds": round(elapsed_s, 1),
    }


def run(
    robots: int,
    fps: float,
    seconds: float,
    dashboards: int = 0,
    url: str | None = None,
    admin_token: str | None = None,
    detector_seconds: float = 10.0,
    scene: str = "wall",
) -> dict[str, Any]:
    """The whole benchmark: every robot's frames of ``scene`` rendered first (not during the load), the raw
    detector and the estimator alone on the first robot's, then the load on the service."""
    if scene not in SCENES:
        raise ValueError(f"scene must be one of {list(SCENES)}")
    rendered = [scene_frames(scene, FRAMES_PER_ROBOT, seed=i) for i in range(robots)]
    camera, frame_sets = rendered[0][0], [frames for _, frames in rendered]
    baselines = {}
    if detector_seconds > 0:
        baselines["detector"] = alone(raw_detector(), frame_sets[0], detector_seconds)
        baselines["estimator_alone"] = alone(pipeline_estimator(camera), frame_sets[0], detector_seconds)
    if url is not None:
        if not admin_token:
            raise ValueError("--url needs --admin-token")
        result = uvloop.run(load(Target(url, admin_token, None), camera, frame_sets, fps, seconds, dashboards))
    else:
        with embedded_server() as target:
            result = uvloop.run(load(target, camera, frame_sets, fps, seconds, dashboards))
    result["scene"] = scene
    for name in ("detector", "estimator_alone"):
        fps, cpu_ms = baselines.get(name, (None, None))
        result[f"{name}_fps"] = None if fps is None else round(fps, 2)
        result[f"{name}_cpu_ms_per_frame"] = None if cpu_ms is None else round(cpu_ms, 2)
    return result
