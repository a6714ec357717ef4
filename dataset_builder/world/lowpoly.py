"""One-time decimation of the robots' visual meshes, cached on disk.

The UR5e visual OBJs hold ~341k triangles for two arms; at 128 px the CPU renderer's cost is dominated by
that geometry, not by the resolution (decimated, a frame took ~50 ms instead of ~180 ms on llvmpipe). Only
meshes that no colliding geom uses are decimated (the arms' visual OBJs, the pedestals): collision
meshes, hence physics, are untouched. Decimation is deterministic and the cached copies are keyed by
the source file's content, so every process renders the same pixels.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import struct
from pathlib import Path

import numpy as np

logger = logging.getLogger(__name__)

KEEP_FRACTION = 0.06
MIN_FACES = 200
_MESH_TAG = re.compile(r"<mesh\b[^>]*>")
_GEOM_TAG = re.compile(r"<geom\b[^>]*>")
_ATTR = re.compile(r'(\w+)="([^"]*)"')


def cache_dir() -> Path:
    """Where decimated meshes are cached (`$ROBODESC_CACHE` or ~/.cache/robodesc)."""
    base = os.environ.get("ROBODESC_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "robodesc")
    return Path(base) / "lowpoly"


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    verts, faces = [], []
    with open(path) as f:
        for line in f:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                for k in range(1, len(idx) - 1):  # fan-triangulate polygons
                    faces.append([idx[0], idx[k], idx[k + 1]])
    return np.asarray(verts, np.float64), np.asarray(faces, np.int64)


def _read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    data = path.read_bytes()
    if data[:5] == b"solid" and b"facet" in data[:400]:
        pts = [
            list(map(float, ln.split()[1:4]))
            for ln in data.decode().splitlines()
            if ln.strip().startswith("vertex")
        ]
        v = np.asarray(pts, np.float64)
    else:
        (n,) = struct.unpack("<I", data[80:84])
        rec = np.frombuffer(
            data[84 : 84 + 50 * n], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
        )
        v = rec["v"].reshape(-1, 3).astype(np.float64)
    return v, np.arange(len(v), dtype=np.int64).reshape(-1, 3)


def _merge(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merges duplicate vertices (the OBJs store one vertex per face corner), which decimation needs."""
    uniq, inverse = np.unique(np.round(verts, 7), axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return uniq, faces[keep]


def _write_obj(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    with open(tmp, "w") as f:
        f.writelines(f"v {x:.7f} {y:.7f} {z:.7f}\n" for x, y, z in verts)
        f.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces)
    os.replace(tmp, path)  # atomic: concurrent workers never read a half-written file


def decimated_copy(src: Path, keep: float = KEEP_FRACTION) -> Path:
    """Returns the path of a decimated OBJ copy of mesh `src`, making it on first use."""
    import fast_simplification

    digest = hashlib.sha1(src.read_bytes()).hexdigest()[:16]
    out = cache_dir() / f"{src.stem}-{digest}-{keep:g}.obj"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    verts, faces = _read_obj(src) if src.suffix.lower() == ".obj" else _read_stl(src)
    verts, faces = _merge(verts, faces)
    if len(faces) > MIN_FACES:
        target = 1.0 - max(keep, MIN_FACES / len(faces))
        verts, faces = fast_simplification.simplify(verts.astype(np.float32), faces.astype(np.int32), target)
    _write_obj(out, np.asarray(verts), np.asarray(faces))
    logger.info("decimated %s: -> %d faces", src.name, len(faces))
    return out


def visual_mesh_names(xml: str) -> set[str]:
    """Meshes referenced only by visual geoms (group 1, no collisions), never by a colliding geom."""
    visual, colliding = set(), set()
    for tag in _GEOM_TAG.findall(xml):
        attrs = dict(_ATTR.findall(tag))
        if "mesh" not in attrs:
            continue
        is_visual = attrs.get("group") == "1" or (
            attrs.get("contype") == "0" and attrs.get("conaffinity") == "0"
        )
        (visual if is_visual else colliding).add(attrs["mesh"])
    return visual - colliding


def decimate_meshes(xml: str, keep: float = KEEP_FRACTION) -> str:
    """Rewrites an MJCF string so that its visual meshes point at decimated cached copies."""
    visual = visual_mesh_names(xml)

    def swap(match: re.Match) -> str:
        tag = match.group(0)
        attrs = dict(_ATTR.findall(tag))
        name, file = attrs.get("name", ""), attrs.get("file", "")
        if name not in visual:
            return tag
        src = Path(file)
        if not src.is_file():
            return tag
        return tag.replace(f'file="{file}"', f'file="{decimated_copy(src, keep)}"')

    return _MESH_TAG.sub(swap, xml)
