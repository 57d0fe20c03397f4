"""IFC import: one pass of IfcOpenShell's geometry iterator turns an IFC2X3/IFC4 file into a `Building`.

The iterator triangulates every product in world coordinates and in metres, whatever the file's own length
unit; the spatial structure gives each element its storey (exporters leave elevations wrong, containment is
what they mean). Doors, windows and wall-mounted items become `Component`s measured from their geometry and
their host wall (`app.bim.components`). A file that is not usable IFC raises `InputError` before any geometry
is built; an element whose geometry fails is one entry of `Building.warnings` and the rest imports. The
iterator runs in a child process (`app.bim.triangulation`), so a file that crashes IfcOpenShell is refused too.
"""

from __future__ import annotations

import mmap
import os
import re
from collections.abc import Callable, Collection
from pathlib import Path

import ifcopenshell
import ifcopenshell.ifcopenshell_wrapper
import ifcopenshell.util.element
import ifcopenshell.util.placement
import ifcopenshell.util.unit

from app.bim.building import Building, Element, Storey
from app.bim.cache import load_building, save_building
from app.bim.components import (
    COMPONENT_CLASSES,
    MALFORMED,
    WALL_CLASS,
    element_warning,
    is_component,
    measure_components,
)
from app.bim.plan_shapes import element_footprint, element_obb
from app.bim.triangulation import EXCLUDED_CLASSES, default_threads, triangulate, unusable_file
from app.core.problems import InputError

SHARED_IFC_DIR = Path(__file__).resolve().parents[3] / "shared" / "data" / "ifc"  # public test models
MAX_ENTITIES = 2_000_000  # far above any single building's model; beyond it a file is refused as hostile
SUPPORTED_SCHEMAS = ("IFC2X3", "IFC4", "IFC4X3")
_HEADER_BYTES = 64 * 1024
_TRAILER = b"END-ISO-10303-21;"
_SCHEMA = re.compile(rb"FILE_SCHEMA\s*\(\s*\(\s*'([^']*)'", re.IGNORECASE)
_ENTITY = re.compile(rb"#\d+\s*=")

Progress = Callable[[int, int], None]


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
                raise unusable_file(path.name, "the file is empty")
            with mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ) as data:
                header = data[:_HEADER_BYTES]
                if not header.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"ISO-10303-21;"):
                    raise unusable_file(path.name, "not an IFC-SPF file (no ISO-10303-21 header)")
                schema = _SCHEMA.search(header)
                if schema is None:
                    raise unusable_file(path.name, "the header names no FILE_SCHEMA")
                name = schema.group(1).decode("ascii", "replace").upper()
                if not name.startswith(SUPPORTED_SCHEMAS):
                    raise unusable_file(path.name, f"schema {name!r} is not one of {', '.join(SUPPORTED_SCHEMAS)}")
                if _TRAILER not in data[max(0, len(data) - 4096) :]:
                    raise unusable_file(path.name, "the file is truncated (no END-ISO-10303-21; at its end)")
                count = sum(1 for _ in _ENTITY.finditer(data))
                if count > max_entities:
                    raise unusable_file(path.name, f"{count} entities is more than the limit of {max_entities}")
    except OSError as exc:
        raise unusable_file(path.name, f"cannot be read: {exc.strerror or exc}") from exc
    try:
        return ifcopenshell.open(str(path))
    except Exception as exc:  # IfcOpenShell raises its own error types for syntax and schema errors
        raise unusable_file(path.name, f"IfcOpenShell cannot parse it: {exc}") from exc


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


def _check_classes(classes: Collection[str]) -> None:
    """Refuse class names that no IFC schema knows (a typo would otherwise select nothing, silently)."""
    known = {
        declaration.name().lower()
        for schema in ("IFC2X3", "IFC4", "IFC4X3_ADD2")
        for declaration in ifcopenshell.ifcopenshell_wrapper.schema_by_name(schema).declarations()
    }
    for index, name in enumerate(classes):
        if name.lower() not in known:
            raise InputError.at(
                "Unknown IFC class", f"{name!r} is no entity of IFC2X3, IFC4 or IFC4X3", "classes", index
            )


def _selection(
    model: ifcopenshell.file, classes: Collection[str] | None
) -> tuple[list[ifcopenshell.entity_instance], list | None]:
    """The products to import and the iterator's include list (None: every product but the excluded)."""
    products = [p for p in model.by_type("IfcProduct") if not _wanted(p, EXCLUDED_CLASSES)]
    if classes is None:
        return products, None
    needed = [p for p in products if _wanted(p, classes)]
    parts = [part for p in needed for part in ifcopenshell.util.element.get_decomposition(p)]
    hosts = [p for p in products if p.is_a(WALL_CLASS)] if any(is_component(p) for p in needed) else []
    include = list({p.id(): p for p in needed + parts + hosts}.values())
    return include, include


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
    `progress(done, total)` is called as elements are triangulated. A malformed element (its geometry, type or
    containment) is left out with a warning; a malformed model (no project, units, storeys) is an InputError.
    """
    if classes is not None:
        _check_classes(classes)
    model = open_model(path, max_entities=max_entities)
    if not model.by_type("IfcProject"):
        raise unusable_file(Path(path).name, "the model holds no IfcProject")
    try:
        unit_scale_m = float(ifcopenshell.util.unit.calculate_unit_scale(model))
        storeys = _storeys(model, unit_scale_m)
        selected, include = _selection(model, classes)
    except MALFORMED as exc:
        raise unusable_file(Path(path).name, f"its units or spatial structure are malformed: {exc}") from exc
    warnings, expected = [], {}
    for product in selected:
        try:
            if _has_body(product):
                expected[product.id()] = product
        except MALFORMED as exc:
            warnings.append(element_warning(product, f"its representation is malformed: {exc}"))
    total = len(expected)

    memo: dict[int, str | None] = {}
    meshes: dict[int, Element] = {}
    shapes = triangulate(path, model, threads or default_threads(), include)
    for done, mesh in enumerate(shapes, 1):
        product = model.by_id(mesh.step_id)
        try:
            meshes[mesh.step_id] = Element(
                guid=mesh.guid,
                ifc_class=mesh.ifc_class,
                name=str(product.Name or ""),
                type_name=_type_name(product),
                storey=_storey_of(product, memo),
                vertices=mesh.vertices,
                faces=mesh.faces,
            )
        except MALFORMED as exc:
            warnings.append(element_warning(product, f"its type or containment is malformed: {exc}"))
        if progress is not None:
            progress(min(done, total), total)
    warned = {w["guid"] for w in warnings}
    warnings += [
        element_warning(p, "its geometry could not be built; left out")
        for key, p in expected.items()
        if key not in meshes and p.GlobalId not in warned
    ]

    candidates = [p for p in selected if is_component(p) and (classes is None or _wanted(p, classes))]
    components, component_warnings = measure_components(model, candidates, meshes, lambda p: _storey_of(p, memo))
    warned = {w["guid"] for w in warnings}
    # In the file's order: the iterator's threads finish elements in an order of their own.
    elements = [meshes[key] for key in sorted(meshes) if classes is None or _wanted(model.by_id(key), classes)]
    if progress is not None and len(meshes) != total:
        progress(total, total)  # elements that failed count as done
    return Building(
        schema=model.schema,
        unit_scale_m=unit_scale_m,
        storeys=storeys,
        elements=elements,
        components=components,
        warnings=warnings + [w for w in component_warnings if w["guid"] not in warned],
    )


# The cache and the plan shapes live in their own modules; the import's callers find them here too.
__all__ = [
    "COMPONENT_CLASSES",
    "MAX_ENTITIES",
    "SHARED_IFC_DIR",
    "element_footprint",
    "element_obb",
    "load_building",
    "open_model",
    "read_ifc",
    "save_building",
]
