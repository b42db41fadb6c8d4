"""Marker targets: a marker map (nominal pose of each feature in the target frame).

A target is a set of *features*, each with an id, a pose ``T_target_marker`` in the target frame and P
points in its own frame (the same template for every feature):

* ArUco markers (P = 4, the default): marker frame (docs/conventions.md) with origin at the centre, z out
  of the printed face, corners in OpenCV ArUco order (top-left, top-right, bottom-right, bottom-left seen
  from the front) at (-s/2, s/2, 0), (s/2, s/2, 0), (s/2, -s/2, 0), (-s/2, -s/2, 0) for side length s;
* chessboard / ChArUco saddle corners (P = 1): the feature frame is a translation to the corner, the
  template is the origin (:func:`fgcal.vision.boards.board_target`).

A ``rigid`` target (a printed board, docs/targets.md) has exactly known geometry: solvers do not estimate
its feature poses, and its target frame is the board's own frame (no reference marker at the identity).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fgcal import validate
from fgcal.errors import InputError
from fgcal.kinematics.lie import check_transform


def marker_corners_local(marker_length: float) -> np.ndarray:
    """(4, 3) corners of a marker of side ``marker_length`` [m] in its own frame, OpenCV order."""
    h = marker_length / 2
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass(frozen=True)
class MarkerMap:
    """A set of ArUco markers rigidly attached to one target.

    Attributes:
        dictionary: OpenCV predefined dictionary name, e.g. ``"DICT_4X4_50"``.
        marker_length: side of each marker's black square [m].
        T_target_marker: marker id -> (4, 4) pose of the marker in the target frame.
        reference_marker: id whose frame is the target frame.
        faces: optional body geometry for rendering and visibility: the planar faces of the target
            (:class:`TargetFace`, marker faces and bare ones); empty for a bare set of markers.
        points_local: (P, 3) points of every feature in its own frame [m]; None: the 4 corners of a
            marker of side ``marker_length`` (:func:`marker_corners_local`). Saddle corners: ``zeros((1, 3))``.
        rigid: the geometry is known exactly (a printed board): solvers keep it fixed, and the target frame
            is the board frame (``reference_marker`` need not be at the identity).
    """

    dictionary: str
    marker_length: float
    T_target_marker: dict[int, np.ndarray] = field(default_factory=dict)
    reference_marker: int = 0
    faces: tuple[TargetFace, ...] = field(default=(), compare=False)
    points_local: np.ndarray | None = field(default=None, compare=False)
    rigid: bool = False

    def __post_init__(self) -> None:
        if not float(self.marker_length) > 0:
            raise InputError(f"marker_length must be > 0 [m], got {self.marker_length}")
        poses = {int(k): np.asarray(v, dtype=float) for k, v in self.T_target_marker.items()}
        for k, T in poses.items():
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise InputError(f"marker {k}: pose must be a finite 4x4 transform, got shape {T.shape}")
        object.__setattr__(self, "T_target_marker", poses)
        faces = tuple(f if isinstance(f, TargetFace) else TargetFace(*f) for f in self.faces)
        on_faces = [f.marker_id for f in faces if f.marker_id is not None]
        if len(on_faces) != len(set(on_faces)):
            raise InputError(f"duplicate marker id(s) on faces: {sorted(on_faces)}")
        unknown = sorted(set(on_faces) - set(poses))
        if unknown:
            raise InputError(f"faces carry marker id(s) {unknown} that have no pose in T_target_marker")
        object.__setattr__(self, "faces", faces)
        if self.points_local is not None:
            pts = np.asarray(self.points_local, dtype=float)
            if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1 or not np.all(np.isfinite(pts)):
                raise InputError(f"points_local must be a finite (P, 3) array [m], got shape {pts.shape}")
            object.__setattr__(self, "points_local", pts)
        object.__setattr__(self, "rigid", bool(self.rigid))

    @property
    def ids(self) -> list[int]:
        return sorted(self.T_target_marker)

    def feature_points_local(self) -> np.ndarray:
        """(P, 3) points of one feature in its own frame [m] (the 4 marker corners unless ``points_local``)."""
        return marker_corners_local(self.marker_length) if self.points_local is None else self.points_local

    @property
    def points_per_feature(self) -> int:
        """P: 4 for markers, 1 for saddle corners."""
        return 4 if self.points_local is None else len(self.points_local)

    def corners_target(self, ids: list[int] | None = None) -> np.ndarray:
        """(len(ids), P, 3) points of the given features (default: all, sorted) in the target frame [m]."""
        ids = self.ids if ids is None else ids
        local = self.feature_points_local()
        T = np.stack([self.T_target_marker[i] for i in ids])
        return (T[:, None, :3, :3] @ local[None, :, :, None])[..., 0] + T[:, None, :3, 3]

    def to_dict(self, include_faces: bool = False) -> dict:
        """The ``target:`` mapping of dataset.yaml; see :func:`marker_map_to_dict`."""
        return marker_map_to_dict(self, include_faces)

    @classmethod
    def from_dict(cls, data: dict, where: str = "target", error: type[Exception] = InputError) -> MarkerMap:
        """A MarkerMap from the ``target:`` mapping of dataset.yaml; see :func:`marker_map_from_dict`."""
        return marker_map_from_dict(data, where, error)


# ---------------------------------------------------------------------------------------------------------
# Faces, generators and the dataset.yaml mapping
# ---------------------------------------------------------------------------------------------------------

# Relative side of the white square a face-less marker is drawn on (1 + quiet zone on each side).
DEFAULT_FACE_SCALE = 1.5


@dataclass(frozen=True)
class TargetFace:
    """One planar, convex face of a target body.

    Attributes:
        polygon_target: (N, 3) vertices in the target frame [m], counter-clockwise seen from the front
            (right-handed about the outward normal).
        marker_id: id of the marker centred on this face, or None for a bare (grey) face.
    """

    polygon_target: np.ndarray
    marker_id: int | None = None

    def __post_init__(self) -> None:
        poly = np.asarray(self.polygon_target, dtype=float)
        if poly.ndim != 2 or poly.shape[1] != 3 or poly.shape[0] < 3 or not np.all(np.isfinite(poly)):
            raise InputError(f"face polygon must be a finite (N >= 3, 3) array [m], got shape {poly.shape}")
        object.__setattr__(self, "polygon_target", poly)
        if self.marker_id is not None:
            object.__setattr__(self, "marker_id", int(self.marker_id))
        n = _newell_normal(poly)
        if np.linalg.norm(n) < 1e-12:
            raise InputError("face polygon is degenerate (zero area)")
        off_plane = np.abs((poly - poly.mean(axis=0)) @ (n / np.linalg.norm(n))).max()
        if off_plane > 1e-6 * max(1.0, np.ptp(poly, axis=0).max()):
            raise InputError(f"face polygon is not planar (a vertex is {off_plane:.3g} m off its plane)")

    @property
    def normal_target(self) -> np.ndarray:
        """(3,) outward unit normal in the target frame."""
        n = _newell_normal(self.polygon_target)
        return n / np.linalg.norm(n)

    @property
    def centre_target(self) -> np.ndarray:
        """(3,) vertex centroid in the target frame [m]."""
        return self.polygon_target.mean(axis=0)


def _newell_normal(poly: np.ndarray) -> np.ndarray:
    """Area-weighted normal (Newell's method) of a planar polygon; its norm is twice the area."""
    return np.cross(poly, np.roll(poly, -1, axis=0)).sum(axis=0)


def face_normals_target(marker_map: MarkerMap) -> dict[int, np.ndarray]:
    """Marker id -> (3,) unit normal (the marker's z axis, out of the printed face) in the target frame."""
    return {i: T[:3, 2] / np.linalg.norm(T[:3, 2]) for i, T in marker_map.T_target_marker.items()}


def target_faces(marker_map: MarkerMap) -> tuple[TargetFace, ...]:
    """The faces a renderer draws: the map's own faces, or one white square per marker when it has none.

    A default face is a square of side ``DEFAULT_FACE_SCALE * marker_length`` centred on its marker.
    """
    faces = getattr(marker_map, "faces", ())
    if faces:
        return tuple(faces)
    local = marker_corners_local(DEFAULT_FACE_SCALE * marker_map.marker_length)[::-1]  # counter-clockwise
    out = []
    for i in marker_map.ids:
        T = marker_map.T_target_marker[i]
        out.append(TargetFace(local @ T[:3, :3].T + T[:3, 3], i))
    return tuple(out)


def _marker_pose_on_face(face: TargetFace, x_hint: np.ndarray | None = None) -> np.ndarray:
    """T_body_marker of a marker centred on ``face``: z = face normal, y = body +z projected on the face.

    When the face is horizontal (normal parallel to body z) the marker's x axis is body +x (or ``x_hint``).
    """
    z = face.normal_target
    up = np.array([0.0, 0.0, 1.0])
    y = up - (up @ z) * z
    if np.linalg.norm(y) < 1e-9:
        x = np.array([1.0, 0.0, 0.0]) if x_hint is None else np.asarray(x_hint, dtype=float)
        x = x - (x @ z) * z
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
    else:
        y /= np.linalg.norm(y)
        x = np.cross(y, z)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = face.centre_target
    return T


def _check_marker_fits(face: TargetFace, T_body_marker: np.ndarray, marker_length: float,
                       marker_id: int) -> None:
    """InputError unless the marker's square lies inside its (convex) face polygon."""
    R, p = T_body_marker[:3, :3], T_body_marker[:3, 3]
    poly2 = ((face.polygon_target - p) @ R)[:, :2]  # face in marker coordinates
    corners2 = marker_corners_local(marker_length)[:, :2]
    edges = np.roll(poly2, -1, axis=0) - poly2
    rel = corners2[:, None, :] - poly2[None, :, :]
    cross = edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0]  # > 0: left of edge (inside)
    tol = 1e-9 * max(1.0, marker_length)
    if np.any(cross < -tol):
        extent = np.ptp(poly2, axis=0)
        raise InputError(f"marker {marker_id}: a {marker_length:g} m marker does not fit on its face "
                         f"({extent[0]:g} x {extent[1]:g} m); use a smaller marker_length or larger faces")


def _build_target(faces_body: list[TargetFace], T_body_marker: dict[int, np.ndarray], marker_length: float,
                  dictionary: str, reference_marker: int) -> MarkerMap:
    """MarkerMap whose target frame is the reference marker's frame; faces and poses moved into it."""
    from fgcal.kinematics.lie import inv_se3

    for face in faces_body:
        if face.marker_id is not None:
            _check_marker_fits(face, T_body_marker[face.marker_id], marker_length, face.marker_id)
    if reference_marker not in T_body_marker:
        raise InputError(f"reference_marker {reference_marker} is not one of the marker ids "
                         f"{sorted(T_body_marker)}")
    T_target_body = inv_se3(T_body_marker[reference_marker])
    poses = {i: T_target_body @ T for i, T in T_body_marker.items()}
    poses[reference_marker] = np.eye(4)
    R, p = T_target_body[:3, :3], T_target_body[:3, 3]
    faces = tuple(TargetFace(f.polygon_target @ R.T + p, f.marker_id) for f in faces_body)
    return MarkerMap(dictionary, marker_length, poses, reference_marker, faces=faces)


def _check_ids(ids: list[int]) -> None:
    values, counts = np.unique(np.asarray(ids, dtype=int), return_counts=True)
    dup = values[counts > 1].tolist()
    if dup:
        raise InputError(f"duplicate marker id(s) {dup}: every marker of a target needs its own id")
    if any(i < 0 for i in ids):
        raise InputError(f"marker ids must be >= 0, got {sorted(ids)}")


def rhombicuboctahedron_target(marker_length: float, edge_length: float, dictionary: str = "DICT_4X4_50",
                               ids: list[int] | None = None) -> MarkerMap:
    """The paper's RAM: a truncated rhombicuboctahedron with a marker on each of its 13 square faces.

    A regular rhombicuboctahedron of edge ``a = edge_length`` [m] has its vertices at all permutations of
    (±1, ±1, ±(1+√2)) · a/2 (body frame: centre at the origin, z up). It is cut by the plane z = -a/2, the
    lower edge of its equatorial ring, so what remains is

    * the top square (normal +z)                                    -> marker ids[0] (the reference),
    * the 4 squares of the upper ring, normals (±1, 0, 1)/√2, (0, ±1, 1)/√2, by azimuth 0°, 90°, 180°, 270°
                                                                    -> markers ids[1:5],
    * the 8 squares of the equatorial ring, normals at azimuth 0°, 45°, ..., 315°  -> markers ids[5:13],
    * the 4 triangles of the upper ring, normals (±1, ±1, 1)/√3 (no marker, grey),
    * the regular octagon of the cut at z = -a/2 (side a, no marker): the mounting face.

    Markers are centred on their faces with z out of the face; a marker's y axis is the body's +z
    projected onto its face (x on the top face is body +x). The target frame is the top marker's frame:
    body centre at (0, 0, -(1+√2)·a/2) in it. ``ids`` defaults to 0..12.
    """
    a = float(edge_length)
    if not a > 0:
        raise InputError(f"edge_length must be > 0 [m], got {edge_length}")
    if float(marker_length) > a:
        raise InputError(f"marker_length {marker_length:g} m is larger than the face edge_length {a:g} m; "
                         "a marker must fit on its square face (leave a white quiet zone)")
    ids = list(range(13)) if ids is None else [int(i) for i in ids]
    if len(ids) != 13:
        raise InputError(f"the rhombicuboctahedron target has 13 markers, got {len(ids)} ids")
    _check_ids(ids)
    s2 = np.sqrt(2.0)
    base = np.array([1.0, 1.0, 1.0 + s2]) * a / 2
    verts = []
    for perm in ((0, 1, 2), (0, 2, 1), (2, 0, 1)):
        for signs in np.ndindex(2, 2, 2):
            v = base[list(perm)] * (1 - 2 * np.array(signs))
            verts.append(v)
    verts = np.unique(np.round(np.array(verts), 12), axis=0)  # 24 vertices
    kept = verts[verts[:, 2] > -a / 2 - 1e-9]                  # the cut keeps z >= -a/2

    def polygon(normal: np.ndarray) -> np.ndarray:
        n = normal / np.linalg.norm(normal)
        d = (kept @ n).max()
        on = kept[np.abs(kept @ n - d) < 1e-9 * max(1.0, a)]
        c = on.mean(axis=0)
        u = on[0] - c
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        ang = np.arctan2((on - c) @ w, (on - c) @ u)
        return on[np.argsort(ang)]  # counter-clockwise about n

    normals: list[tuple[np.ndarray, int | None]] = [(np.array([0.0, 0.0, 1.0]), ids[0])]
    for k, az in enumerate(np.arange(4) * np.pi / 2):
        normals.append((np.array([np.cos(az), np.sin(az), 1.0]), ids[1 + k]))
    for k, az in enumerate(np.arange(8) * np.pi / 4):
        normals.append((np.array([np.cos(az), np.sin(az), 0.0]), ids[5 + k]))
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        normals.append((np.array([sx, sy, 1.0]), None))
    faces = [TargetFace(polygon(np.round(n, 15)), mid) for n, mid in normals]
    bottom = kept[np.abs(kept[:, 2] + a / 2) < 1e-9 * max(1.0, a)]
    ang = np.arctan2(bottom[:, 1], bottom[:, 0])
    faces.append(TargetFace(bottom[np.argsort(-ang)], None))  # clockwise seen from above = ccw about -z
    T_body_marker = {f.marker_id: _marker_pose_on_face(f) for f in faces if f.marker_id is not None}
    return _build_target(faces, T_body_marker, float(marker_length), dictionary, ids[0])


def cube_target(marker_length: float, cube_size: float, dictionary: str = "DICT_4X4_50",
                ids: list[int] | None = None) -> MarkerMap:
    """A cube of side ``cube_size`` [m] with markers on 5 faces; the bottom (-z) face is the mount (grey).

    Marker ids (default 0..4) go on the faces with normals +z (the reference), +x, +y, -x, -y. Orientation
    rule and target frame as in :func:`rhombicuboctahedron_target`.
    """
    c = float(cube_size)
    if not c > 0:
        raise InputError(f"cube_size must be > 0 [m], got {cube_size}")
    if float(marker_length) > c:
        raise InputError(f"marker_length {marker_length:g} m is larger than the cube face {c:g} m")
    ids = list(range(5)) if ids is None else [int(i) for i in ids]
    if len(ids) != 5:
        raise InputError(f"the cube target has 5 markers, got {len(ids)} ids")
    _check_ids(ids)
    h = c / 2
    sq = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])  # ccw in (u, v)

    def face(n: np.ndarray, u: np.ndarray, marker_id: int | None) -> TargetFace:
        v = np.cross(n, u)
        return TargetFace(h * n + sq[:, :1] * u + sq[:, 1:] * v, marker_id)

    ex, ey, ez = np.eye(3)
    faces = [face(ez, ex, ids[0]), face(ex, ey, ids[1]), face(ey, -ex, ids[2]), face(-ex, -ey, ids[3]),
             face(-ey, ex, ids[4]), face(-ez, ex, None)]
    T_body_marker = {f.marker_id: _marker_pose_on_face(f) for f in faces if f.marker_id is not None}
    return _build_target(faces, T_body_marker, float(marker_length), dictionary, ids[0])


def planar_faces_target(face_poses: list[np.ndarray], marker_length: float,
                        face_size: float | tuple[float, float] | list[tuple[float, float]],
                        dictionary: str = "DICT_4X4_50", ids: list[int] | None = None,
                        reference_marker: int | None = None) -> MarkerMap:
    """A target from any set of rectangular faces, one marker centred on each.

    Args:
        face_poses: T_body_face (4, 4) of each face in any body frame: origin at the face centre, z out of
            the face; the marker takes the face's axes (its x along the face's x).
        marker_length: marker side [m].
        face_size: face side [m], (width, height) [m] along the face's (x, y), or one pair per face.
        ids: marker ids (default 0..n-1); reference_marker: id of the target frame (default ids[0]).

    Rendering treats the faces as the faces of a convex body (painter's algorithm); non-convex sets are
    drawn correctly as long as no face pierces another.
    """
    poses = [np.asarray(T, dtype=float) for T in face_poses]
    if not poses:
        raise InputError("planar_faces_target needs at least one face pose")
    for k, T in enumerate(poses):
        check_transform(T, f"face_poses[{k}] (T_body_face)", InputError)
    ids = list(range(len(poses))) if ids is None else [int(i) for i in ids]
    if len(ids) != len(poses):
        raise InputError(f"got {len(ids)} ids for {len(poses)} faces")
    _check_ids(ids)
    sizes = np.asarray(face_size, dtype=float)
    if sizes.ndim == 0:
        sizes = np.full((len(poses), 2), float(sizes))
    elif sizes.shape == (2,):
        sizes = np.tile(sizes, (len(poses), 1))
    if sizes.shape != (len(poses), 2) or not np.all(sizes > 0):
        raise InputError(f"face_size must be > 0: a side, (width, height) or one pair per face [m]; "
                         f"got shape {sizes.shape}")
    faces, T_body_marker = [], {}
    for T, (w, h), i in zip(poses, sizes, ids, strict=True):
        local = np.array([[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0], [-w / 2, h / 2, 0]])
        faces.append(TargetFace(local @ T[:3, :3].T + T[:3, 3], i))
        T_body_marker[i] = T.copy()
    ref = ids[0] if reference_marker is None else int(reference_marker)
    return _build_target(faces, T_body_marker, float(marker_length), dictionary, ref)


def marker_map_to_dict(marker_map: MarkerMap, include_faces: bool = False) -> dict:
    """The ``target:`` mapping of dataset.yaml (``type: marker-map``); ``faces`` only if asked for.

    ``faces`` (an fgcal extension) is a list of ``{polygon: [[x, y, z], ...], marker: id or null}`` in the
    target frame [m]; renderers use it, solvers ignore it.
    """
    from fgcal.kinematics.lie import quat_wxyz_from_matrix

    markers = {}
    for i in marker_map.ids:
        T = marker_map.T_target_marker[i]
        markers[int(i)] = {"xyz": [float(x) for x in T[:3, 3]],
                           "quat_wxyz": [float(x) for x in quat_wxyz_from_matrix(T[:3, :3])]}
    out = {"type": "marker-map", "dictionary": str(marker_map.dictionary),
           "marker_length": float(marker_map.marker_length),
           "reference_marker": int(marker_map.reference_marker), "markers": markers}
    if marker_map.points_local is not None:
        out["points_local"] = [[float(x) for x in p] for p in marker_map.points_local]
    if marker_map.rigid:
        out["rigid"] = True
    faces = getattr(marker_map, "faces", ())
    if include_faces and faces:
        out["faces"] = [{"polygon": [[float(x) for x in v] for v in f.polygon_target],
                         "marker": f.marker_id} for f in faces]
    return out


#: the keys of a ``type: marker-map`` target (any other is an error, :func:`fgcal.validate.allowed_keys`)
#: feature ids a marker map may hold: markers and board features, and a ChArUco ``features: both`` map's marker
#: corners (fgcal.vision.boards.MARKER_CORNER_ID_BASE + 4 x marker id + corner)
MAX_FEATURE_IDS = 5 * validate.MAX_COUNT
MARKER_MAP_KEYS = ("type", "dictionary", "marker_length", "markers", "reference_marker", "rigid", "faces",
                   "points_local")


def marker_map_from_dict(data: dict, where: str = "target", error: type[Exception] = InputError) -> MarkerMap:
    """Inverse of :func:`marker_map_to_dict`; poses may be ``{xyz, quat_wxyz}`` or ``{matrix}``.

    Errors are raised as ``error`` (e.g. DatasetError when reading dataset.yaml) and name ``where``.
    """
    from fgcal.kinematics.lie import make_transform, matrix_from_quat_wxyz

    if not isinstance(data, dict):
        raise error(f"{where}: expected a mapping with type, dictionary, marker_length, markers; "
                    f"got {data!r}")
    if data.get("type", "marker-map") != "marker-map":
        raise error(f"{where}.type: expected 'marker-map', got {data.get('type')!r}")
    validate.allowed_keys(data, MARKER_MAP_KEYS, where, error)
    missing = [k for k in ("dictionary", "marker_length", "markers") if k not in data]
    if missing:
        raise error(f"{where}: missing key(s) {missing}")
    if not isinstance(data["markers"], dict) or not data["markers"]:
        raise error(f"{where}.markers: expected a mapping id -> {{xyz, quat_wxyz}}, got {data['markers']!r}")
    poses: dict[int, np.ndarray] = {}
    for key, pose in data["markers"].items():
        i = validate.marker_id(key, f"{where}.markers", error, MAX_FEATURE_IDS, "a marker map")
        if i in poses:
            raise error(f"{where}.markers: duplicate marker id {i} (keys {key!r} and {i!r} are the same id)")
        w = f"{where}.markers.{key}"
        if not isinstance(pose, dict) or not ("matrix" in pose or {"xyz", "quat_wxyz"} <= set(pose)):
            raise error(f"{w}: expected {{xyz: [x, y, z], quat_wxyz: [w, x, y, z]}} or {{matrix: 4x4}}, got "
                        f"{validate.show(pose)}")
        validate.allowed_keys(pose, ("matrix",) if "matrix" in pose else ("xyz", "quat_wxyz"), w, error)
        if "matrix" in pose:
            T = validate.rigid_transform(pose["matrix"], f"{w}.matrix", error)
        else:
            q = validate.unit_quaternion(pose["quat_wxyz"], f"{w}.quat_wxyz", error)
            T = make_transform(matrix_from_quat_wxyz(q), validate.float_array(pose["xyz"], (3,), f"{w}.xyz", error))
        poses[i] = T
    ref = validate.integer(data.get("reference_marker", 0), f"{where}.reference_marker", error)
    if ref not in poses:
        raise error(f"{where}.reference_marker: {ref} is not one of the marker ids {sorted(poses)}")
    rigid = data.get("rigid", False)
    if not isinstance(rigid, bool):
        raise error(f"{where}.rigid: expected true or false, got {rigid!r}")
    if not rigid and np.abs(poses[ref] - np.eye(4)).max() > 1e-6:
        raise error(f"{where}.markers.{ref}: the reference marker's frame is the target frame, its pose must "
                    "be the identity")
    faces = []
    for k, f in enumerate(validate.sequence(data.get("faces") or [], f"{where}.faces", error)):
        w = f"{where}.faces[{k}]"
        f = validate.mapping(f, w, error, known=("polygon", "marker"))
        marker = f.get("marker")
        try:
            faces.append(TargetFace(validate.float_array(f.get("polygon"), (None, 3), f"{w}.polygon", error),
                                    None if marker is None else validate.integer(marker, f"{w}.marker", error)))
        except InputError as exc:
            raise error(f"{w}: invalid face ({exc})") from None
    points = data.get("points_local")
    points = None if points is None else validate.float_array(points, (None, 3), f"{where}.points_local", error)
    # a chessboard's saddle-corner map has no ArUco dictionary ("")
    no_dict = points is not None and data["dictionary"] == ""
    try:
        return MarkerMap("" if no_dict else validate.text(data["dictionary"], f"{where}.dictionary", error, max_len=64),
                         validate.length(data["marker_length"], f"{where}.marker_length", error), poses, ref,
                         faces=tuple(faces), points_local=points, rigid=rigid)
    except InputError as exc:
        raise error(f"{where}: {exc}") from None
