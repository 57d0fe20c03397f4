"""Benchmark: `read_ifc` against IfcOpenShell's geometry iterator alone, on the same file and threads.

The floor is what any importer must pay: `ifcopenshell.open` and one pass of `ifcopenshell.geom.iterator` in
world coordinates (openings excluded, as the import does), taking every shape's vertex and face buffers.
`read_ifc` adds the header checks, the child process, the spatial structure, the components and their host
walls. Runs alternate (floor, import, floor, ...) so load from other work on the machine hits both alike; the
best of `--repeat` is reported, with the median. Peak memory is measured in a fresh process per side (maximum
resident set of the process and its children) and, for the import, tracemalloc's peak of Python allocations.

    python -m bench.bim_import [--repeat 3] [--threads N] [FILE.ifc ...]

Without files: the shared duplex and IfcOpenHouse models and the sample flat. Prints one JSON line per file.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import statistics
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import ifcopenshell
import ifcopenshell.geom

from app.bim.ifc import SHARED_IFC_DIR, read_ifc
from app.bim.sample_flat import write_sample_flat
from app.bim.triangulation import EXCLUDED_CLASSES, default_threads


def iterator_alone(path: Path, threads: int) -> int:
    """The floor: parse, then one iterator pass taking each shape's buffers; the number of shapes."""
    model = ifcopenshell.open(str(path))
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    iterator = ifcopenshell.geom.iterator(settings, model, threads, exclude=list(EXCLUDED_CLASSES))
    count = 0
    if iterator.initialize():
        while True:
            geometry = iterator.get().geometry
            _ = geometry.verts_buffer, geometry.faces_buffer
            count += 1
            if not iterator.next():
                break
    return count


def import_building(path: Path, threads: int) -> int:
    return len(read_ifc(path, threads=threads).elements)


def _max_rss_mib() -> float:
    usage = (resource.getrusage(who).ru_maxrss for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    return max(usage) / 1024  # Linux reports KiB


def _peak_rss_mb(side: str, path: Path, threads: int, queue: multiprocessing.Queue) -> None:
    before = _max_rss_mib()  # the interpreter with NumPy, shapely and IfcOpenShell loaded
    tracemalloc_peak = None
    if side == "import":
        tracemalloc.start()
        import_building(path, threads)
        tracemalloc_peak = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    else:
        iterator_alone(path, threads)
    queue.put((before, _max_rss_mib(), tracemalloc_peak))


def peak_memory(side: str, path: Path, threads: int) -> tuple[float, float, float | None]:
    """(RSS MiB before, peak RSS MiB, tracemalloc peak MiB or None) of one run of `side` in a fresh process."""
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    process = context.Process(target=_peak_rss_mb, args=(side, path, threads, queue))
    process.start()
    result = queue.get()
    process.join()
    return result


def _timed(run: Callable[[Path, int], int], path: Path, threads: int) -> tuple[float, int]:
    start = time.perf_counter()
    count = run(path, threads)
    return time.perf_counter() - start, count


def measure(path: Path, threads: int, repeat: int) -> dict:
    floor_s, import_s = [], []
    shapes = elements = 0
    for _ in range(repeat):
        seconds, shapes = _timed(iterator_alone, path, threads)
        floor_s.append(seconds)
        seconds, elements = _timed(import_building, path, threads)
        import_s.append(seconds)
    floor_before, floor_rss, _ = peak_memory("floor", path, threads)
    import_before, import_rss, import_traced = peak_memory("import", path, threads)
    return {
        "file": path.name,
        "threads": threads,
        "elements": elements,
        "iterator_shapes": shapes,
        "iterator_best_s": round(min(floor_s), 3),
        "import_best_s": round(min(import_s), 3),
        "iterator_elements_per_s": round(shapes / min(floor_s), 1),
        "import_elements_per_s": round(elements / min(import_s), 1),
        "ratio_best": round(min(import_s) / min(floor_s), 3),
        "ratio_median": round(statistics.median(import_s) / statistics.median(floor_s), 3),
        "iterator_peak_rss_mib": round(floor_rss, 1),
        "import_peak_rss_mib": round(import_rss, 1),
        "iterator_rss_growth_mib": round(floor_rss - floor_before, 1),
        "import_rss_growth_mib": round(import_rss - import_before, 1),
        "import_tracemalloc_peak_mib": round(import_traced, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--threads", type=int, default=default_threads())
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        files = args.files
        if not files:
            flat = Path(scratch) / "sample-flat.ifc"
            write_sample_flat(flat)
            files = [SHARED_IFC_DIR / "duplex.ifc", SHARED_IFC_DIR / "IfcOpenHouse_IFC4.ifc", flat]
        for path in files:
            print(json.dumps(measure(path, args.threads, args.repeat)), flush=True)


if __name__ == "__main__":
    main()
