"""Mesh files of a robot model: `package://`, `file://` and plain URIs resolved to files, the files
read with trimesh (pycollada for DAE) and handed to core as plain vertex and triangle arrays.

Lookup of ``package://NAME/PATH``, in order (CONTRACT.md, "Mesh files"): each ``--package-path DIR``
(DIR holds a folder NAME, or is itself the package NAME), the settings' ``[robot] package_path``,
each ``ROS_PACKAGE_PATH`` entry, each ``AMENT_PREFIX_PATH`` entry's ``share/NAME``, then the URDF
file's own folder and its parents. ``file://`` and plain paths are taken as they are, relative to
the URDF file's folder. A mesh that cannot be found or read is a ModelError naming the URI, every
place searched and the option to pass: cs never runs on a model with geometry silently missing.

Hostile files are refused before a library sees them: more than MAX_MESH_BYTES on disk, a binary
STL whose header claims more triangles than the file holds, a DAE (XML) declaring entities, more
than MAX_TRIANGLES triangles.
"""

from __future__ import annotations

import os
import re
import struct
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.model import MeshData, Primitive, RobotModel
from ..errors import ModelError, brief

#: Largest mesh file read (a detailed collision mesh is a few MB; a visual one rarely 100 MB).
MAX_MESH_BYTES = 256 * 1024 * 1024
#: Most triangles accepted in one mesh file (collision meshes have hundreds to tens of thousands).
MAX_TRIANGLES = 5_000_000
FORMATS = {".stl": "stl", ".obj": "obj", ".dae": "dae"}
FLAG = "--package-path"


@dataclass(frozen=True)
class PackageLookup:
    """Where `package://NAME/...` is looked for, in order (see the module docstring)."""

    flag_paths: tuple[str, ...] = ()
    settings_paths: tuple[str, ...] = ()
    ros_package_path: tuple[str, ...] = ()
    ament_prefix_path: tuple[str, ...] = ()
    urdf_dir: str | None = None
    env_read: bool = field(default=False, compare=False)

    @classmethod
    def from_env(
        cls,
        flag_paths: Iterable[str | os.PathLike[str]] = (),
        settings_paths: Iterable[str | os.PathLike[str]] = (),
        urdf_file: str | os.PathLike[str] | None = None,
        environ: dict[str, str] | None = None,
    ) -> PackageLookup:
        """The lookup for a URDF file (None: the model came from a log) and the environment."""
        env = os.environ if environ is None else environ

        def split(var: str) -> tuple[str, ...]:
            return tuple(p for p in env.get(var, "").split(os.pathsep) if p)

        return cls(
            flag_paths=tuple(str(p) for p in flag_paths),
            settings_paths=tuple(str(p) for p in settings_paths),
            ros_package_path=split("ROS_PACKAGE_PATH"),
            ament_prefix_path=split("AMENT_PREFIX_PATH"),
            urdf_dir=None if urdf_file is None else str(Path(urdf_file).resolve().parent),
            env_read=True,
        )

    def roots(self, package: str) -> list[tuple[str, Path]]:
        """Candidate folders of package `package`, in lookup order, with the route that named each:
        every one is searched for the file in turn."""
        out: list[tuple[str, Path]] = []

        def holder(route: str, d: Path) -> None:
            if d.name == package:  # DIR is itself the package
                out.append((route, d))
            out.append((route, d / package))

        for s in self.flag_paths:
            holder(FLAG, Path(s))
        for s in self.settings_paths:
            holder("[robot] package_path", Path(s))
        for s in self.ros_package_path:
            holder("ROS_PACKAGE_PATH", Path(s))
        for s in self.ament_prefix_path:
            out.append(("AMENT_PREFIX_PATH", Path(s) / "share" / package))
        if self.urdf_dir is not None:
            here = Path(self.urdf_dir)
            for d in (here, *here.parents):
                holder("the URDF's folder and parents", d)
        return out

    def package_dirs(self, package: str) -> list[Path]:
        """Existing folders of package `package` found by the lookup, in order, without repeats."""
        seen: list[Path] = []
        for _route, d in self.roots(package):
            if d not in seen and d.is_dir():
                seen.append(d)
        return seen

    def allowed_dirs(self) -> list[Path]:
        """Folders a model may read files from: every lookup root and the URDF's folder (for xacro:
        includes and $(find) stay inside these)."""
        out = [Path(p) for p in (*self.flag_paths, *self.settings_paths, *self.ros_package_path)]
        out += [Path(p) / "share" for p in self.ament_prefix_path]
        if self.urdf_dir is not None:
            out.append(Path(self.urdf_dir))
        return out

    def describe(self, package: str) -> str:
        """The places searched for `package`, as one line."""

        def lst(xs: Sequence[str], suffix: str = "") -> str:
            return ", ".join(x + suffix for x in xs) if xs else "none"

        parts = [
            f"{FLAG} ({lst(self.flag_paths)})",
            f"settings [robot] package_path ({lst(self.settings_paths)})",
            f"ROS_PACKAGE_PATH ({lst(self.ros_package_path) if self.ros_package_path else 'unset'})",
            "AMENT_PREFIX_PATH ("
            + (
                lst(self.ament_prefix_path, f"/share/{package}")
                if self.ament_prefix_path
                else "unset"
            )
            + ")",
        ]
        if self.urdf_dir is not None:
            parts.append(f"the URDF's folder {self.urdf_dir} and its parents")
        else:
            parts.append("no URDF folder (the model came from the log)")
        return "; ".join(parts)


_PKG = re.compile(r"^package://([^/]+)/(.+)$")


def resolve_uri(uri: str, lookup: PackageLookup, where: str = "") -> Path:
    """The file a mesh URI names; ModelError naming the URI, the places searched and the flag."""
    w = f"{where}: " if where else ""
    if uri.startswith("package://"):
        m = _PKG.match(uri)
        if not m:
            raise ModelError(f"{w}mesh URI '{uri}' is not package://NAME/PATH.")
        package, rel = m.group(1), m.group(2)
        if os.path.isabs(rel) or ".." in Path(rel).parts:
            raise ModelError(f"{w}mesh URI '{uri}' leaves its package (absolute or '..' path).")
        dirs = lookup.package_dirs(package)
        for d in dirs:
            f = d / rel
            if f.is_file():
                return f
        if dirs:
            tried = ", ".join(str(d / rel) for d in dirs)
            raise ModelError(
                f"{w}mesh '{uri}' not found: package '{package}' is at {', '.join(map(str, dirs))} "
                f"but has no file {rel} (tried {tried}); pass {FLAG} DIR for the right copy."
            )
        raise ModelError(
            f"{w}mesh '{uri}' not found: package '{package}' is in none of: "
            f"{lookup.describe(package)}. Pass {FLAG} DIR (DIR holding the folder '{package}')."
        )
    if uri.startswith("file://"):
        path = Path(uri[len("file://") :])
    elif "://" in uri:
        raise ModelError(
            f"{w}mesh URI '{uri}' has a scheme cs cannot read (use package://, file:// or a path)."
        )
    else:
        path = Path(uri)
    if not path.is_absolute():
        if lookup.urdf_dir is None:
            raise ModelError(
                f"{w}mesh '{uri}' is a relative path but the model has no folder (it came from the "
                "log); pass --urdf FILE, or use package:// URIs with --package-path DIR."
            )
        path = Path(lookup.urdf_dir) / path
    if not path.is_file():
        raise ModelError(
            f"{w}mesh '{uri}' not found: no file {path}"
            + (
                " (relative paths are taken from the URDF's folder)"
                if not Path(uri).is_absolute() and not uri.startswith("file:///")
                else ""
            )
            + f"; fix the path, or use package:// URIs with {FLAG} DIR."
        )
    return path


def _check_stl(data_head: bytes, size: int, path: Path, uri: str) -> None:
    """Refuse a binary STL whose triangle count disagrees with its size (before any allocation)."""
    if size < 84:
        return  # too small for a binary STL: ASCII, or trimesh reports it
    (n,) = struct.unpack("<I", data_head[80:84])
    if 84 + 50 * n == size:
        return  # a consistent binary STL
    if data_head[:5].lower() == b"solid":
        return  # ASCII
    if n > MAX_TRIANGLES:
        raise ModelError(
            f"mesh '{uri}' ({path}): binary STL header claims {n} triangles, over the "
            f"{MAX_TRIANGLES} limit."
        )
    if 84 + 50 * n > size:
        raise ModelError(
            f"mesh '{uri}' ({path}): binary STL header claims {n} triangles but the file holds "
            f"{(size - 84) // 50}: it is truncated or not an STL."
        )


def _dae_asset(head: bytes, path: Path, uri: str) -> tuple[float, str]:
    """Refuse entity declarations in a DAE (XML) file; return its unit (m) and up axis."""
    from xml.parsers import expat

    if re.search(rb"<!ENTITY|<!DOCTYPE[^>]*\[", head, re.IGNORECASE):
        raise ModelError(
            f"mesh '{uri}' ({path}): the DAE declares XML entities; a Collada file needs none "
            "(refused: entity expansion can exhaust memory)."
        )
    unit, up = 1.0, "Z_UP"
    state = {"in_up": False, "depth": 0}
    chunks: list[str] = []

    class _Done(Exception):
        pass

    def start(name: str, attrs: dict[str, str]) -> None:
        nonlocal unit
        state["depth"] += 1
        tag = name.rsplit(":", 1)[-1].rsplit("}", 1)[-1]
        if tag == "unit" and "meter" in attrs:
            try:
                unit = float(attrs["meter"])
            except ValueError:
                raise ModelError(
                    f"mesh '{uri}' ({path}): <unit meter='{attrs['meter']}'> is not a number."
                ) from None
        elif tag == "up_axis":
            state["in_up"] = True
        elif tag not in (
            "COLLADA",
            "asset",
            "contributor",
            "created",
            "modified",
            "author",
            "authoring_tool",
            "unit",
            "up_axis",
            "comments",
            "source_data",
            "copyright",
            "keywords",
            "revision",
            "subject",
            "title",
        ):
            raise _Done

    def end(name: str) -> None:
        state["in_up"] = False
        if name.rsplit(":", 1)[-1].endswith("asset"):
            raise _Done

    def chars(text: str) -> None:
        if state["in_up"]:
            chunks.append(text)

    p = expat.ParserCreate(namespace_separator="}")
    p.StartElementHandler = start
    p.EndElementHandler = end
    p.CharacterDataHandler = chars
    try:
        p.Parse(head, False)
    except _Done:
        pass
    except expat.ExpatError as err:
        raise ModelError(f"mesh '{uri}' ({path}): the DAE is not well-formed XML: {err}.") from None
    if chunks:
        up = "".join(chunks).strip().upper()
    if not (np.isfinite(unit) and unit > 0):
        raise ModelError(f"mesh '{uri}' ({path}): <unit meter='{unit}'> must be positive.")
    return unit, up


#: Collada up axes to the URDF's z-up frame (as ROS tools read them).
_UP = {
    "Z_UP": np.eye(3),
    "Y_UP": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "X_UP": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
}


def read_mesh_file(
    path: str | os.PathLike[str], uri: str | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) (file units converted to metres for DAE) and faces (m, 3) of a mesh file;
    duplicate vertices merged. ModelError naming the URI and the file for anything unreadable."""
    p = Path(path)
    u = uri or str(p)
    fmt = FORMATS.get(p.suffix.lower())
    if fmt is None:
        raise ModelError(
            f"mesh '{u}' ({p}): format '{p.suffix}' is not supported (STL, OBJ or DAE)."
        )
    try:
        size = p.stat().st_size
    except OSError as err:
        raise ModelError(f"mesh '{u}' ({p}): cannot read: {brief(err)}.") from None
    if size > MAX_MESH_BYTES:
        raise ModelError(
            f"mesh '{u}' ({p}): the file is {size / 2**20:.0f} MiB, over the "
            f"{MAX_MESH_BYTES // 2**20} MiB limit for a collision mesh; decimate it."
        )
    if size == 0:
        raise ModelError(f"mesh '{u}' ({p}): the file is empty.")
    try:
        with open(p, "rb") as fh:
            head = fh.read(1 << 16)
    except OSError as err:
        raise ModelError(f"mesh '{u}' ({p}): cannot read: {brief(err)}.") from None
    R_up, unit = np.eye(3), 1.0
    if fmt == "stl":
        _check_stl(head, size, p, u)
    elif fmt == "dae":
        unit, up = _dae_asset(head, p, u)
        if up not in _UP:
            raise ModelError(
                f"mesh '{u}' ({p}): <up_axis>{up}</up_axis> is not X_UP, Y_UP or Z_UP."
            )
        R_up = _UP[up]
    import trimesh

    try:
        loaded = trimesh.load(str(p), file_type=fmt, force="mesh", process=False)
    except ModelError:
        raise
    except Exception as err:  # whatever the reader raises on a broken file
        raise ModelError(
            f"mesh '{u}' ({p}): cannot read the {fmt.upper()} file: {type(err).__name__}: "
            f"{brief(err)}."
        ) from None
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    verts = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=float).reshape(-1, 3)
    if faces.shape[0] == 0:
        raise ModelError(f"mesh '{u}' ({p}): the {fmt.upper()} file holds no triangles.")
    if faces.shape[0] > MAX_TRIANGLES:
        raise ModelError(
            f"mesh '{u}' ({p}): {faces.shape[0]} triangles, over the {MAX_TRIANGLES} limit."
        )
    if not np.isfinite(verts).all():
        raise ModelError(f"mesh '{u}' ({p}): the file has non-finite vertex coordinates.")
    if faces.min() < 0 or faces.max() >= verts.shape[0]:
        raise ModelError(f"mesh '{u}' ({p}): a face refers to a vertex that does not exist.")
    verts = (verts * unit) @ R_up.T
    return _merge_vertices(verts, faces)


def _merge_vertices(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bit-identical vertices merged (STL stores each triangle's corners separately), degenerate
    faces (a repeated vertex index) dropped: adjacency then follows shared edges."""
    uniq, inv = np.unique(verts, axis=0, return_inverse=True)
    f = inv.reshape(-1)[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return np.ascontiguousarray(uniq), np.ascontiguousarray(f[keep])


_CACHE: dict[tuple[str, int, int], tuple[np.ndarray, np.ndarray]] = {}
_LOCK = threading.Lock()


def load_mesh(path: Path, uri: str) -> tuple[np.ndarray, np.ndarray]:
    """read_mesh_file, cached per file (path, size, mtime): a batch reads each mesh once."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    with _LOCK:
        hit = _CACHE.get(key)
    if hit is None:
        hit = read_mesh_file(path, uri)
        with _LOCK:
            if len(_CACHE) > 256:
                _CACHE.clear()
            _CACHE[key] = hit
    return hit


def resolve_meshes(model: RobotModel, lookup: PackageLookup, origin: str = "URDF") -> RobotModel:
    """The model with every mesh collision element loaded; ModelError at the first one that
    cannot be found or read (the model is never used with geometry missing)."""
    todo = model.unloaded_meshes()
    if not todo:
        return model
    loaded: dict[int, MeshData] = {}
    for prim in todo:
        where = f"{origin}: <link '{prim.link}'> <collision '{prim.name}'>"
        path = resolve_uri(prim.uri, lookup, where)
        try:
            verts, faces = load_mesh(path, prim.uri)
        except ModelError as err:
            raise ModelError(f"{where}: {err}") from None
        loaded[id(prim)] = MeshData(verts * prim.scale, faces, source=prim.uri)
    return model.with_meshes(loaded)


def mesh_report(model: RobotModel, lookup: PackageLookup) -> list[tuple[str, str, str, str]]:
    """Per collision element (link, kind, what, status): for `cs info`. Meshes are resolved and
    read; a failure is reported in the status, not raised."""
    rows: list[tuple[str, str, str, str]] = []
    for link in model.links.values():
        for prim in link.collisions:
            if prim.kind != "mesh":
                rows.append((link.name, prim.kind, _prim_text(prim), "primitive"))
                continue
            try:
                path = resolve_uri(prim.uri, lookup)
                _v, f = load_mesh(path, prim.uri)
                rows.append((link.name, "mesh", prim.uri, f"resolved: {f.shape[0]} triangles"))
            except ModelError as err:
                rows.append((link.name, "mesh", prim.uri, f"NOT RESOLVED: {err}"))
    return rows


def _prim_text(prim: Primitive) -> str:
    if prim.kind == "sphere":
        return f"radius {prim.radius:g} m"
    if prim.kind == "cylinder":
        return f"radius {prim.radius:g} m, length {prim.length:g} m"
    return "size " + " x ".join(f"{v:g}" for v in prim.size) + " m"


__all__ = [
    "MAX_MESH_BYTES",
    "MAX_TRIANGLES",
    "PackageLookup",
    "load_mesh",
    "mesh_report",
    "read_mesh_file",
    "resolve_meshes",
    "resolve_uri",
]
