"""The dashboard's 3D scene: the 3-DOF rig driven by its motor angles, and the aircraft with its trail.

Frames. polarstar works in NED world axes and FRD body axes; viser's world is z-up. The view uses
``x = North, y = West, z = Up`` (and FLU for bodies), i.e. ``v_viser = D v_ned`` with
``D = diag(1, -1, -1)``, a half turn about x. A rotation converts as ``R_viser = D R_ned D``. This
module is the only place that knows; everything above it stays NED/FRD.

The rig is posed from the **motor angles** (what the drives do), not from the commanded attitude:
``(alpha', beta', gamma') = zyz_from_motors(m)`` poses the turntable (``Rz(alpha')``) and the
gimbal ring (``Ry(beta')``), and ``kinematics.forward(m)`` poses the cab.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kinematics import forward, rotation_xyz, zyz_from_motors

#: NED -> viser (z up): x North, y West, z Up
D_VISER_NED = np.diag([1.0, -1.0, -1.0])

#: where the rig's pivot sits in the view (m, viser world); the base stands on the grid at z = 0
PIVOT_VISER_M = np.array([0.0, 0.0, 1.0])
TURNTABLE_Z_M = 0.25
#: where the aircraft is drawn (its trail is drawn relative to it)
AIRCRAFT_VISER_M = np.array([0.0, 3.5, 1.5])
#: the trail is shrunk to fit within this radius around the aircraft (m, view)
TRAIL_FIT_RADIUS_M = 2.5


def ned_to_viser(v_ned) -> np.ndarray:
    """Vectors (..., 3) from NED (or FRD) to the viser view's z-up (or FLU) axes."""
    return np.asarray(v_ned, dtype=float) @ D_VISER_NED.T


def rotation_to_viser(R_ned) -> np.ndarray:
    """``R_viser = D R_ned D`` for a rotation between NED/FRD-style frames."""
    return D_VISER_NED @ np.asarray(R_ned, dtype=float) @ D_VISER_NED


def wxyz_of(R) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix (viser's ``SO3.from_matrix``, w >= 0)."""
    from viser import transforms  # viser loads only with a view (a headless run never imports it)

    q = transforms.SO3.from_matrix(np.asarray(R, dtype=float)).wxyz
    return -q if q[0] < 0 else q


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(b: float) -> np.ndarray:
    c, s = math.cos(b), math.sin(b)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True)
class RigPose:
    """Poses of the rig's moving parts in the view, from motor angles.

    - ``turntable_viser``: world rotation of the yaw turntable (``Rz(alpha')``);
    - ``gimbal_local_viser``: the gimbal ring relative to the turntable (``Ry(beta')``);
    - ``cab_viser``: world rotation of the cab (from ``forward``);
    - ``cab_rad``: the cab attitude ``(yaw, pitch, roll)`` from ``forward`` (XYZ fixed angles);
    - ``head_viser_m``: the pilot's head in the view (m).
    """

    turntable_viser: np.ndarray
    gimbal_local_viser: np.ndarray
    cab_viser: np.ndarray
    cab_rad: tuple[float, float, float]
    head_viser_m: np.ndarray


def rig_pose(motors_rad, head_offset_m: float) -> RigPose:
    m1, m2, m3 = (float(m) for m in motors_rad)
    alpha, beta, _gamma = (float(v) for v in zyz_from_motors(m1, m2, m3))
    yaw, pitch, roll = (float(v) for v in forward(m1, m2, m3))
    R_world_cab = rotation_xyz(yaw, pitch, roll)
    head_ned = R_world_cab @ np.array([0.0, 0.0, -head_offset_m])
    return RigPose(
        turntable_viser=rotation_to_viser(_rz(alpha)),
        gimbal_local_viser=rotation_to_viser(_ry(beta)),
        cab_viser=rotation_to_viser(R_world_cab),
        cab_rad=(yaw, pitch, roll),
        head_viser_m=PIVOT_VISER_M + ned_to_viser(head_ned),
    )


def aircraft_rotation_viser(attitude_rad) -> np.ndarray:
    """View rotation of an aircraft with attitude ``(yaw psi, pitch theta, roll phi)`` (rad)."""
    return rotation_to_viser(rotation_xyz(*(float(a) for a in attitude_rad)))


def trail_points(positions_ned_m: np.ndarray, fit_radius_m: float = TRAIL_FIT_RADIUS_M) -> tuple[np.ndarray, float]:
    """The path, relative to its newest point, in the view and shrunk to ``fit_radius_m``.

    Returns ``(points (n, 3) in the view around AIRCRAFT_VISER_M, scale)``; the scale never
    exceeds 1/20 (so a hovering drone's wobble is not blown up).
    """
    p = np.asarray(positions_ned_m, dtype=float).reshape(-1, 3)
    if p.shape[0] == 0:
        return np.zeros((0, 3)), 0.05
    rel = ned_to_viser(p - p[-1])
    extent = float(np.max(np.linalg.norm(rel, axis=1))) if rel.size else 0.0
    scale = 0.05 if extent <= 0 else min(0.05, fit_radius_m / extent)
    return AIRCRAFT_VISER_M + scale * rel, scale


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------


def torus_mesh(major_m: float, minor_m: float, n_major: int = 48, n_minor: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A torus around the local z axis: ``(vertices (n, 3) float32, faces (m, 3) uint32)``."""
    u = np.linspace(0, 2 * np.pi, n_major, endpoint=False)
    v = np.linspace(0, 2 * np.pi, n_minor, endpoint=False)
    U, V = np.meshgrid(u, v, indexing="ij")
    x = (major_m + minor_m * np.cos(V)) * np.cos(U)
    y = (major_m + minor_m * np.cos(V)) * np.sin(U)
    z = minor_m * np.sin(V)
    verts = np.stack([x, y, z], axis=-1).reshape(-1, 3).astype(np.float32)
    faces = []
    for i in range(n_major):
        for j in range(n_minor):
            a = i * n_minor + j
            b = ((i + 1) % n_major) * n_minor + j
            c = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
            d = i * n_minor + (j + 1) % n_minor
            faces += [(a, b, c), (a, c, d)]
    return verts, np.array(faces, dtype=np.uint32)


class SceneView:
    """Builds the scene once on a viser server, then :meth:`update` moves it (refresh thread only)."""

    def __init__(self, server, head_offset_m: float) -> None:
        self.server = server
        self.head_offset_m = head_offset_m
        sc = server.scene
        sc.set_up_direction("+z")
        sc.add_grid("/grid", width=12.0, height=12.0, cell_size=0.5, section_size=1.0, position=(0.0, 1.5, 0.0))
        sc.add_light_hemisphere("/light/sky", sky_color=(255, 255, 255), ground_color=(120, 120, 120), intensity=1.2)
        sc.add_light_directional("/light/sun", intensity=1.5, wxyz=tuple(wxyz_of(_ry(0.6) @ _rz(0.4))))
        # fixed base
        sc.add_cylinder("/rig/base", radius=0.9, height=0.1, color=(90, 90, 100), position=(0.0, 0.0, 0.05))
        sc.add_cylinder("/rig/post", radius=0.08, height=0.7, color=(110, 110, 120), position=(0.0, 0.0, 0.45))
        # yaw turntable (alpha'), with uprights carrying the gimbal ring's axis
        pz = float(PIVOT_VISER_M[2])
        self.turntable = sc.add_frame("/rig/turntable", show_axes=False, position=(0.0, 0.0, TURNTABLE_Z_M))
        sc.add_cylinder("/rig/turntable/disc", radius=0.8, height=0.04, color=(60, 110, 170))
        sc.add_box("/rig/turntable/pointer", color=(240, 200, 40), dimensions=(0.35, 0.06, 0.05), position=(0.6, 0.0, 0.03))
        h = pz - TURNTABLE_Z_M
        for side, y in (("l", 0.86), ("r", -0.86)):
            sc.add_box(f"/rig/turntable/upright_{side}", color=(60, 110, 170), dimensions=(0.08, 0.06, h), position=(0.0, y, h / 2))
        # gimbal ring (beta'), tilting about the turntable's y axis at pivot height
        self.gimbal = sc.add_frame("/rig/turntable/gimbal", show_axes=False, position=(0.0, 0.0, h))
        tv, tf = torus_mesh(0.82, 0.03)
        sc.add_mesh_simple("/rig/turntable/gimbal/ring", tv, tf, color=(200, 120, 40))
        # cab (from forward kinematics), FLU in its own frame; the pivot is its origin
        self.cab = sc.add_frame("/rig/cab", show_axes=False, position=tuple(PIVOT_VISER_M))
        sc.add_box("/rig/cab/floor", color=(170, 170, 180), dimensions=(1.1, 0.75, 0.04), position=(0.05, 0.0, -0.45))
        sc.add_box("/rig/cab/seat_pan", color=(40, 40, 45), dimensions=(0.45, 0.45, 0.08), position=(-0.02, 0.0, -0.22))
        sc.add_box("/rig/cab/seat_back", color=(40, 40, 45), dimensions=(0.08, 0.45, 0.7), position=(-0.28, 0.0, 0.12))
        sc.add_box("/rig/cab/panel", color=(30, 60, 40), dimensions=(0.06, 0.6, 0.3), position=(0.55, 0.0, -0.05))
        sc.add_icosphere("/rig/cab/head", radius=0.11, color=(220, 40, 40), position=(0.0, 0.0, head_offset_m))
        sc.add_frame("/rig/cab/head_axes", axes_length=0.3, axes_radius=0.012, position=(0.0, 0.0, head_offset_m))
        sc.add_label("/rig/cab/head_label", "pilot's head", position=(0.0, 0.0, head_offset_m + 0.2))
        # aircraft: a small plane in FLU, attitude from the source, trail of its path
        self.aircraft = sc.add_frame("/aircraft", show_axes=False, position=tuple(AIRCRAFT_VISER_M))
        sc.add_box("/aircraft/fuselage", color=(230, 230, 235), dimensions=(1.0, 0.12, 0.12))
        sc.add_box("/aircraft/wing", color=(60, 120, 200), dimensions=(0.25, 1.3, 0.02), position=(0.08, 0.0, 0.0))
        sc.add_box("/aircraft/htail", color=(60, 120, 200), dimensions=(0.14, 0.45, 0.02), position=(-0.44, 0.0, 0.0))
        sc.add_box("/aircraft/fin", color=(200, 60, 60), dimensions=(0.14, 0.02, 0.22), position=(-0.44, 0.0, 0.11))
        sc.add_box("/aircraft/nose", color=(240, 200, 40), dimensions=(0.08, 0.08, 0.08), position=(0.52, 0.0, 0.0))
        self.trail = sc.add_line_segments("/trail", np.zeros((1, 2, 3), dtype=np.float32), colors=(40, 90, 220), thickness=4.0, thickness_units="screen")
        self.trail_label = sc.add_label("/trail_label", "aircraft path", position=tuple(AIRCRAFT_VISER_M + np.array([0.0, 0.0, 0.5])))
        self.scale = 0.05
        self._last_pose_in: tuple | None = None
        self._last_att: tuple | None = None
        self._last_pose: RigPose | None = None
        server.initial_camera.position = (4.5, -3.5, 3.2)
        server.initial_camera.look_at = (0.0, 1.6, 1.0)

    def update(self, motors_rad, attitude_rad, trail_ned_m: np.ndarray | None) -> RigPose:
        """Pose the rig and the aircraft; ``trail_ned_m``: a new path to draw (None: keep the drawn one).
        Nothing is sent when nothing moved (a paused or held cab costs no traffic)."""
        motors = tuple(float(m) for m in motors_rad)
        att = None if attitude_rad is None else tuple(float(a) for a in attitude_rad)
        if motors == self._last_pose_in and att == self._last_att and (trail_ned_m is None or len(trail_ned_m) < 2):
            return self._last_pose
        pose = rig_pose(motors, self.head_offset_m)
        with self.server.atomic():
            if motors != self._last_pose_in:
                self.turntable.wxyz = wxyz_of(pose.turntable_viser)
                self.gimbal.wxyz = wxyz_of(pose.gimbal_local_viser)
                self.cab.wxyz = wxyz_of(pose.cab_viser)
            if att is not None and att != self._last_att:
                self.aircraft.wxyz = wxyz_of(aircraft_rotation_viser(att))
            if trail_ned_m is not None and len(trail_ned_m) >= 2:
                pts, self.scale = trail_points(trail_ned_m)
                segs = np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)
                self.trail.points = segs
        self._last_pose_in, self._last_att, self._last_pose = motors, att, pose
        return pose
