"""IfcOpenShell's geometry iterator, run in a child process so that a file that crashes it cannot crash us.

The iterator is C++ (OpenCASCADE underneath): a hostile file, e.g. a placement relative to itself, overflows
its stack and kills the process. The child comes from multiprocessing's fork server, a single-threaded process
that has IfcOpenShell imported: forking the importing process itself (the service, with its server, database
and detector threads) can leave the child stuck on a lock another thread held at the fork, which happened in
CI. The child opens the file again and sends the meshes back over a pipe as they are built (in batches, 0.1 s
apart). If the child dies or stops sending for `stall_timeout_s`, the import is refused with an `InputError`
that says how far it got; nothing of the half-built geometry is returned.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from collections.abc import Iterator
from multiprocessing.connection import Connection
from pathlib import Path
from typing import NamedTuple

import ifcopenshell
import ifcopenshell.geom
import numpy as np

from app.core.problems import InputError

EXCLUDED_CLASSES = ("IfcOpeningElement",)  # already cut out of their hosts by the iterator
STALL_TIMEOUT_S = 300.0  # no element in this long: the kernel is stuck on the file
BATCH_S = 0.1  # the child sends what it has built at least this often


class Mesh(NamedTuple):
    """One product's triangulated body: world coordinates in metres, faces indexing the vertices."""

    step_id: int
    guid: str
    ifc_class: str
    vertices: np.ndarray  # (N, 3) float64
    faces: np.ndarray  # (M, 3) int32


def unusable_file(filename: str, msg: str) -> InputError:
    """The error for an IFC file that cannot be imported, located at the file's name."""
    return InputError.at("Unusable IFC file", msg, filename)


def geometry_settings() -> ifcopenshell.geom.settings:
    """World coordinates, metres (the iterator's default output unit), triangles: what every pass uses."""
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    return settings


def default_threads() -> int:
    return max(1, min(8, os.cpu_count() or 1))


def iterate_shapes(model: ifcopenshell.file, threads: int, include: list | None = None) -> Iterator:
    """The iterator's shapes one by one, in this process: every product but `EXCLUDED_CLASSES`, or `include`."""
    if include is not None and not include:
        return
    settings = geometry_settings()
    if include is not None:
        iterator = ifcopenshell.geom.iterator(settings, model, threads, include=include)
    else:
        iterator = ifcopenshell.geom.iterator(settings, model, threads, exclude=list(EXCLUDED_CLASSES))
    if not iterator.initialize():
        return
    while True:
        yield iterator.get()
        if not iterator.next():
            return


def _child(sender: Connection, path: str, threads: int, include_ids: list[int] | None) -> None:
    """Send the meshes in batches, at most `BATCH_S` apart: one wake-up of the importer per batch, not per
    element (on a loaded machine each wake-up waits for a time slice), yet progress stays current."""
    model = ifcopenshell.open(path)
    include = None if include_ids is None else [model.by_id(step_id) for step_id in include_ids]
    batch, sent = [], time.monotonic()
    for shape in iterate_shapes(model, threads, include):
        geometry = shape.geometry
        batch.append((shape.id, shape.guid, shape.type, bytes(geometry.verts_buffer), bytes(geometry.faces_buffer)))
        if time.monotonic() - sent >= BATCH_S:
            sender.send(batch)
            batch, sent = [], time.monotonic()
    sender.send(batch)
    sender.send(None)
    sender.close()


def _context() -> multiprocessing.context.BaseContext | None:
    """The fork server where there is one (its children start with IfcOpenShell imported); elsewhere None:
    the caller's process."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return None
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([__name__])
    return context


def triangulate(
    path: str | os.PathLike[str],
    model: ifcopenshell.file,
    threads: int,
    include: list | None = None,
    *,
    stall_timeout_s: float = STALL_TIMEOUT_S,
) -> Iterator[Mesh]:
    """Every product's mesh of the file at `path` (parsed here as `model`), built by IfcOpenShell in a child
    process; `InputError` if the child fails."""
    context = _context()
    if context is None:
        for shape in iterate_shapes(model, threads, include):
            yield _mesh(shape.id, shape.guid, shape.type, shape.geometry.verts_buffer, shape.geometry.faces_buffer)
        return
    filename = Path(path).name
    include_ids = None if include is None else [product.id() for product in include]
    receiver, sender = context.Pipe(duplex=False)
    child = context.Process(target=_child, args=(sender, str(path), threads, include_ids))
    child.start()
    sender.close()
    done = 0
    try:
        while True:
            if not receiver.poll(stall_timeout_s):
                raise InputError.at(
                    "Unusable IFC file",
                    f"triangulation stalled for {stall_timeout_s:g} s after {done} elements",
                    filename,
                )
            try:
                message = receiver.recv()
            except EOFError:
                child.join()
                code = child.exitcode or 0
                how = f"signal {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
                raise InputError.at(
                    "Unusable IFC file",
                    f"IfcOpenShell crashed ({how}) triangulating it after {done} elements",
                    filename,
                ) from None
            if message is None:
                return
            for fields in message:
                done += 1
                yield _mesh(*fields)
    finally:
        receiver.close()
        if child.is_alive():
            child.kill()
        child.join()


def _mesh(step_id: int, guid: str, ifc_class: str, verts: bytes, faces: bytes) -> Mesh:
    return Mesh(
        step_id,
        guid,
        ifc_class,
        np.frombuffer(verts, dtype=np.float64).reshape(-1, 3),
        np.frombuffer(faces, dtype=np.int32).reshape(-1, 3),
    )
