"""IFC import: one pass of IfcOpenShell's geometry iterator turns an IFC2X3/IFC4 file into a `Building`.

The iterator triangulates every product in world coordinates and in metres, whatever the file's own length
unit; the spatial structure gives each element its storey (exporters leave elevations wrong, containment is
what they mean). Doors, windows and wall-mounted items become `Component`s measured from their geometry and
their host wall (`app.bim.components`). A file that is not usable IFC raises `InputError` before any geometry
is built; an element whose geometry fails is one entry of `Building.warnings` and the rest imports.
"""

from __future__ import annotations

import mmap
import os
import re
from collections.abc import Callable, Collection, Iterator
from pathlib import Path

import ifcopenshell
import ifcopenshell.geom
import ifcopenshell.util.element
import ifcopenshell.util.placement
import ifcopenshell.util.unit
import numpy as np

from app.bim.building import Building, Element, Storey
from app.bim.components import COMPONENT_CLASSES, WALL_CLASS, is_component, measure_components
from app.core.problems import InputError

SHARED_IFC_DIR = Path(__file__).resolve().parents[3] / "shared" / "data" / "ifc"  # public test models
MAX_ENTITIES = 2_000_000  # far above any single building's model; beyond it a file is refused as hostile
SUPPORTED_SCHEMAS = ("IFC2X3", "IFC4", "IFC4X3")
EXCLUDED_CLASSES = ("IfcOpeningElement",)  # already cut out of their hosts by the iterator
_HEADER_BYTES = 64 * 1024
_TRAILER = b"END-ISO-10303-21;"
_SCHEMA = re.compile(rb"FILE_SCHEMA\s*\(\s*\(\s*'([^']*)'", re.IGNORECASE)
_ENTITY = re.compile(rb"#\d+\s*=")

Progress = Callable[[int, int], None]


def _refuse(path: Path, msg: str) -> InputError:
    return InputError.at("Unusable IFC file", msg, path.name)


def open_model(path: str | os.PathLike[str], *, max_entities: int = MAX_ENTITIES) -> ifcopenshell.file:
    """Open an IFC-SPF file after checking what IfcOpenShell cannot be trusted to refuse cleanly.

    The header must name a supported schema and the file must end with its trailer (a truncated file would
    otherwise parse into half a model); the entity count is bounded before parsing so a hostile file cannot
    exhaust memory.
    """
    path = Path(path)
    try:
        with path.open("rb") as handle:
            if os.fstat(handle.fileno()).st_size == 0:
                raise _refuse(path, "the file is empty")
            with mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ) as data:
                header = data[:_HEADER_BYTES]
                if not header.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"ISO-10303-21;"):
                    raise _refuse(path, "not an IFC-SPF file (no ISO-10303-21 header)")
                schema = _SCHEMA.search(header)
                if schema is None:
                    raise _refuse(path, "the header names no FILE_SCHEMA")
                name = schema.group(1).decode("ascii", "replace").upper()
                if not name.startswith(SUPPORTED_SCHEMAS):
                    raise _refuse(path, f"schema {name!r} is not one of {', '.join(SUPPORTED_SCHEMAS)}")
                if _TRAILER not in data[max(0, len(data) - 4096) :]:
                    raise _refuse(path, "the file is truncated (no END-ISO-10303-21; at its end)")
                count = sum(1 for _ in _ENTITY.finditer(data))
                if count > max_entities:
                    raise _refuse(path, f"{count} entities is more than the limit of {max_entities}")
    except OSError as exc:
        raise _refuse(path, f"cannot be read: {exc.strerror or exc}") from exc
    try:
        return ifcopenshell.open(str(path))
    except Exception as exc:  # IfcOpenShell raises its own error types for syntax and schema errors
        raise _refuse(path, f"IfcOpenShell cannot parse it: {exc}") from exc


def _storey_of(entity: ifcopenshell.entity_instance, memo: dict[int, str | None]) -> str | None:
    """The name of the storey that contains (or aggregates, or nests) `entity`, from the spatial structure."""
    key = entity.id()
    if key not in memo:
        memo[key] = None  # guards against cyclic decompositions in a hostile file
        if entity.is_a("IfcBuildingStorey"):
            memo[key] = entity.Name or entity.GlobalId
        else:
            parent = (
                ifcopenshell.util.element.get_container(entity)
                or ifcopenshell.util.element.get_aggregate(entity)
                or ifcopenshell.util.element.get_nest(entity)
            )
            memo[key] = _storey_of(parent, memo) if parent is not None else None
    return memo[key]


def _storeys(model: ifcopenshell.file, unit_scale_m: float) -> list[Storey]:
    """Storeys by elevation; the elevation is the storey placement's world z (project units, so scaled)."""
    storeys = []
    for storey in model.by_type("IfcBuildingStorey"):
        if storey.ObjectPlacement is not None:
            z = float(ifcopenshell.util.placement.get_local_placement(storey.ObjectPlacement)[2, 3])
        else:
            z = float(storey.Elevation or 0.0)
        storeys.append(Storey(storey.GlobalId, storey.Name or storey.GlobalId, z * unit_scale_m))
    return sorted(storeys, key=lambda s: s.elevation_m)


def _type_name(entity: ifcopenshell.entity_instance) -> str | None:
    element_type = ifcopenshell.util.element.get_type(entity)
    return element_type.Name if element_type is not None else None


def _wanted(entity: ifcopenshell.entity_instance, classes: Collection[str]) -> bool:
    return any(entity.is_a(name) for name in classes)


def _has_body(product: ifcopenshell.entity_instance) -> bool:
    """Whether the iterator is expected to build a solid for this product (a 3D body representation)."""
    shape = product.Representation
    if shape is None:
        return False
    return any(
        (rep.RepresentationIdentifier or "Body") in ("Body", "Facetation")
        and rep.ContextOfItems.ContextType in ("Model", None)
        for rep in shape.Representations
    )


def _iterate(
    model: ifcopenshell.file, settings: ifcopenshell.geom.settings, threads: int, include: list | None
) -> Iterator:
    """The iterator's shapes, one by one (nothing when no product has geometry)."""
    if include is not None and not include:
        return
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


def geometry_settings() -> ifcopenshell.geom.settings:
    """World coordinates, metres (the iterator's default output unit), triangles: what every pass uses."""
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    return settings


def default_threads() -> int:
    return max(1, min(8, os.cpu_count() or 1))


def read_ifc(
    path: str | os.PathLike[str],
    *,
    classes: Collection[str] | None = None,
    progress: Progress | None = None,
    max_entities: int = MAX_ENTITIES,
    threads: int | None = None,
) -> Building:
    """Import an IFC file: storeys, every element's world mesh in metres, and the components to inspect.

    `classes` (IFC class names, subclasses included: `IfcWall` takes `IfcWallStandardCase`) limits the
    elements and components returned; host walls are still triangulated to orient doors and windows.
    `progress(done, total)` is called as elements are triangulated.
    """
    model = open_model(path, max_entities=max_entities)
    unit_scale_m = float(ifcopenshell.util.unit.calculate_unit_scale(model))
    products = [p for p in model.by_type("IfcProduct") if not _wanted(p, EXCLUDED_CLASSES)]
    include = None
    if classes is not None:
        needed = [p for p in products if _wanted(p, classes)]
        parts = [part for p in needed for part in ifcopenshell.util.element.get_decomposition(p)]
        hosts = [p for p in products if p.is_a(WALL_CLASS)] if any(is_component(p) for p in needed) else []
        include = list({p.id(): p for p in needed + parts + hosts}.values())
    expected = {p.id(): p for p in (include if include is not None else products) if _has_body(p)}
    total = len(expected)

    memo: dict[int, str | None] = {}
    meshes: dict[int, Element] = {}
    for done, shape in enumerate(_iterate(model, geometry_settings(), threads or default_threads(), include), 1):
        product = model.by_id(shape.id)
        geometry = shape.geometry
        meshes[shape.id] = Element(
            guid=shape.guid,
            ifc_class=shape.type,
            name=product.Name or "",
            type_name=_type_name(product),
            storey=_storey_of(product, memo),
            vertices=np.frombuffer(geometry.verts_buffer, dtype=np.float64).reshape(-1, 3),
            faces=np.frombuffer(geometry.faces_buffer, dtype=np.int32).reshape(-1, 3),
        )
        if progress is not None:
            progress(min(done, total), total)

    warnings = [
        {"guid": p.GlobalId, "ifc_class": p.is_a(), "message": "its geometry could not be built; left out"}
        for key, p in expected.items()
        if key not in meshes
    ]
    candidates = [p for p in (include if include is not None else products) if is_component(p)]
    if classes is not None:
        candidates = [p for p in candidates if _wanted(p, classes)]
    components, component_warnings = measure_components(model, candidates, meshes, lambda p: _storey_of(p, memo))
    elements = [e for key, e in meshes.items() if classes is None or _wanted(model.by_id(key), classes)]
    if progress is not None and len(meshes) != total:
        progress(total, total)  # elements that failed count as done
    return Building(
        schema=model.schema,
        unit_scale_m=unit_scale_m,
        storeys=_storeys(model, unit_scale_m),
        elements=elements,
        components=components,
        warnings=warnings + component_warnings,
    )


__all__ = ["COMPONENT_CLASSES", "MAX_ENTITIES", "SHARED_IFC_DIR", "open_model", "read_ifc"]
