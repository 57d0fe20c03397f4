"""Scene pieces for tags: official tag36h11 images as quads, whole bundles on their backing boards."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from app.geometry.transforms import apply
from app.vision.bundles import TagBundle
from app.vision.tag_images import CELLS_BLACK_SQUARE, CELLS_WITH_BORDER, tag_cells
from sim.render import Texture, TexturedQuad

# Texels per tag cell: edges stay sharp until a cell covers more than this many pixels on screen.
TEXELS_PER_CELL = 24
_BORDER_SCALE = CELLS_WITH_BORDER / CELLS_BLACK_SQUARE  # image edge / black-square edge


@lru_cache(maxsize=1024)
def tag_texture(tag_id: int) -> Texture:
    """The official image of ``tag_id`` as a shared texture."""
    return Texture(np.kron(tag_cells(tag_id), np.ones((TEXELS_PER_CELL, TEXELS_PER_CELL), np.uint8)))


def tag_quad(tag_id: int, size_m: float, T_world_tag: np.ndarray, gain: float = 1.0) -> TexturedQuad:
    """The quad of one printed tag (its white border included) at ``T_world_tag``; ``size_m`` is the
    black square's edge. Seen from the front the tag frame is x right, y down, z into the tag."""
    e = size_m * _BORDER_SCALE / 2.0
    corners_tag = np.array([[-e, -e, 0.0], [e, -e, 0.0], [e, e, 0.0], [-e, e, 0.0]])  # image TL, TR, BR, BL
    return TexturedQuad(apply(T_world_tag, corners_tag), tag_texture(tag_id), gain=gain, name=f"tag:{tag_id}")


def plain_quad(corners_world: np.ndarray, grey: int, name: str = "", double_sided: bool = False) -> TexturedQuad:
    """A uniformly coloured quad (board, wall, floor)."""
    return TexturedQuad(corners_world, Texture(np.full((2, 2), grey, np.uint8)), name=name, double_sided=double_sided)


def bundle_quads(
    bundle: TagBundle, T_world_bundle: np.ndarray, board_grey: int | None = 200, board_margin_m: float = 0.02
) -> list[TexturedQuad]:
    """Every tag of ``bundle`` at ``T_world_bundle``, each on its own backing board 1 mm behind it
    (``board_margin_m`` wider than the printed tag; no board when ``board_grey`` is None)."""
    quads = []
    for tag in bundle.tags:
        T_world_tag = T_world_bundle @ tag.T_bundle_tag
        quads.append(tag_quad(tag.id, tag.size_m, T_world_tag))
        if board_grey is not None:
            e = tag.size_m * _BORDER_SCALE / 2.0 + board_margin_m
            board = np.array([[-e, -e, 0.001], [e, -e, 0.001], [e, e, 0.001], [-e, e, 0.001]])
            quads.append(plain_quad(apply(T_world_tag, board), board_grey, name=f"board:{tag.id}"))
    return quads
