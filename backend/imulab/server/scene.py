"""The viser 3D view of the rig: the DH chain posed at the measured joint angles.

Scene frames: the scene's root is level (z up); /world is the rig's base, tilted as the
rig's calibration found it; /world/link1 (after joint 1), /world/tool (after joint 2),
/world/tool/imu (the IMU box on its nominal mount). The chain is the rig as calibrated
(servo 2's axis, the pots), the nominal one until the rig has a calibration.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import viser

from imulab.rig.config import RigConfig, RigGeometry
from imulab.rig.kinematics import RigKinematics, mount_transform, wxyz_tuple

MIN_UPDATE_INTERVAL_S = 0.05
FUSED_POSITION = (0.0, 0.22, 0.46)  # the fused IMU box stands beside the rig's IMU
IMU_BOX_M = (0.08, 0.055, 0.02)  # drawn larger than the chip so its axes can be read
AXES_M = 0.07
# The camera frames the rig (its base is at the origin, the IMU about 0.46 m up).
CAMERA_POSITION = (0.6, -0.53, 0.66)  # near enough that the rig fills most of the frame
CAMERA_LOOK_AT = (0.0, 0.06, 0.33)
CAMERA_FOV_RAD = np.radians(40.0)  # viser's 75° shows the whole table, the rig a speck


def add_labelled_axes(scene: Any, name: str, length: float) -> None:
    """A frame's x, y, z axes (red, green, blue) with their letters at the tips."""
    scene.add_frame(name, axes_length=length, axes_radius=length / 18)
    for i, axis in enumerate("xyz"):
        tip = [0.0, 0.0, 0.0]
        tip[i] = length * 1.15
        scene.add_label(f"{name}/{axis}", axis, position=tuple(tip))


class RigScene:
    """Owns a viser server on its own port and keeps the rig model in it up to date."""

    def __init__(self, host: str, port: int) -> None:
        self.server = viser.ViserServer(host=host, port=port, label="imulab rig", verbose=False)
        self.port = int(self.server.get_port())
        self._lock = threading.Lock()
        self._last_update = 0.0
        self._last_fused = 0.0
        self.q_deg: tuple[float, float] | None = None
        self._kin: RigKinematics | None = None
        self._config: RigConfig | None = None
        self.commanded: tuple[float, float, int] | None = None  # (q1°, q2°, mount) shown
        self.mount = 0  # the mount the IMU box is drawn on
        self._handles: dict[str, Any] = {}
        self.plan_poses = 0  # poses shown by the plan preview
        self.server.gui.configure_theme(show_logo=False, show_share_button=False)
        self.server.gui.main_panel.minimize()  # the rig, not viser's controls, fills the view
        scene = self.server.scene
        scene.set_up_direction("+z")  # before the camera: its pose is read in this frame
        self.server.initial_camera.position = CAMERA_POSITION
        self.server.initial_camera.look_at = CAMERA_LOOK_AT
        self.server.initial_camera.fov = float(CAMERA_FOV_RAD)
        scene.add_grid("/ground", width=1.0, height=1.0, cell_size=0.05, section_size=0.25)
        self.label = scene.add_label("/status", "no rig connected", position=(0.0, 0.0, 0.7))

    def show_rig(
        self, config: RigConfig, mount: int = 0, geometry: RigGeometry | None = None
    ) -> None:
        """Build the rig's bodies for a config (called on connect), as calibrated."""
        with self._lock:
            self._kin = RigKinematics(config, geometry)
            self._config = config
            scene = self.server.scene
            self._handles["world"] = scene.add_frame(
                "/world", show_axes=False, wxyz=wxyz_tuple(self._kin.R_level_base)
            )
            d1 = config.links[0].d_m
            self._handles["base"] = scene.add_cylinder(
                "/world/base", radius=0.03, height=d1, color=(90, 90, 110), position=(0, 0, d1 / 2)
            )
            self._handles["link1"] = scene.add_frame(
                "/world/link1", axes_length=0.08, axes_radius=0.004
            )
            self._handles["servo2"] = scene.add_box(
                "/world/link1/servo2", color=(40, 40, 50), dimensions=(0.05, 0.035, 0.04)
            )
            self._handles["tool"] = scene.add_frame(
                "/world/tool", axes_length=0.1, axes_radius=0.005
            )
            T = mount_transform(config.mounts[mount])
            self._handles["imu"] = scene.add_box(
                "/world/tool/imu",
                color=(30, 120, 200),
                dimensions=IMU_BOX_M,
                position=tuple(T[:3, 3]),
                wxyz=wxyz_tuple(T[:3, :3]),
            )
            add_labelled_axes(scene, "/world/tool/imu/axes", AXES_M)
            self.mount = mount
            self.label.text = f"{config.name}"
        self.update(0.0, 0.0, force=True)

    def show_geometry(self, geometry: RigGeometry | None) -> None:
        """Draw the rig as a new rig calibration found it."""
        with self._lock:
            if self._config is None:
                return
            self._kin = RigKinematics(self._config, geometry)
            self._handles["world"].wxyz = wxyz_tuple(self._kin.R_level_base)
        if self.q_deg is not None:
            self.update(*self.q_deg, force=True)

    @property
    def geometry(self) -> RigGeometry | None:
        return None if self._kin is None else self._kin.geometry

    def show_mount(self, mount: int) -> None:
        """Put the IMU box on the tool as `mount` holds it (the installed mount changed)."""
        with self._lock:
            if self._config is None:
                return
            T = mount_transform(self._config.mounts[mount])
            handle = self._handles["imu"]
            handle.position, handle.wxyz = tuple(T[:3, 3]), wxyz_tuple(T[:3, :3])
            self.mount = mount

    def update(self, q1_deg: float, q2_deg: float, force: bool = False) -> None:
        """Pose the model at measured joint angles; rate-limited unless forced."""
        now = time.monotonic()
        if not force and now - self._last_update < MIN_UPDATE_INTERVAL_S:
            return
        with self._lock:
            if self._kin is None:
                return
            self._last_update = now
            self.q_deg = (q1_deg, q2_deg)
            T1, T_tool = self._kin.link_transforms(q1_deg, q2_deg)
            for name, T in (("link1", T1), ("tool", T_tool)):
                handle = self._handles[name]
                handle.wxyz = wxyz_tuple(T[:3, :3])
                handle.position = tuple(T[:3, 3])
            self.label.text = f"q1 = {q1_deg:6.1f}°   q2 = {q2_deg:6.1f}°"

    def update_commanded(self, q1_deg: float, q2_deg: float, mount: int) -> None:
        """A faint IMU box where the commanded angles put it (a sweep's pose or a jog's goal),
        so the measured rig can be seen getting there."""
        with self._lock:
            if self._kin is None or self._config is None:
                return
            _, T_tool = self._kin.link_transforms(q1_deg, q2_deg)
            T_world_imu = self._level(T_tool @ mount_transform(self._config.mounts[mount]))
            wxyz, position = wxyz_tuple(T_world_imu[:3, :3]), tuple(T_world_imu[:3, 3])
            handle = self._handles.get("commanded")
            if handle is None:
                self._handles["commanded"] = self.server.scene.add_box(
                    "/commanded",
                    color=(30, 120, 200),
                    dimensions=(IMU_BOX_M[0] * 1.1, IMU_BOX_M[1] * 1.1, IMU_BOX_M[2] * 1.4),
                    opacity=0.3,
                    wxyz=wxyz,
                    position=position,
                )
            else:
                handle.wxyz, handle.position = wxyz, position
            self.commanded = (q1_deg, q2_deg, mount)

    def commanded_pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(wxyz, position) of the commanded IMU box as the scene holds it, or None."""
        with self._lock:
            handle = self._handles.get("commanded")
            return (
                None if handle is None else (np.asarray(handle.wxyz), np.asarray(handle.position))
            )

    def update_fused(
        self, R_world_imu: np.ndarray, error_deg: float | None, sigma_deg: float | None = None
    ) -> None:
        """The IMU box at the fused orientation, beside the rig, its angle to the rig's and the
        filter's 1σ (a cone of that half-angle would be sub-pixel: it is written instead)."""
        now = time.monotonic()
        if now - self._last_fused < MIN_UPDATE_INTERVAL_S:
            return
        self._last_fused = now
        with self._lock:
            if "fused" not in self._handles:
                scene = self.server.scene
                self._handles["fused"] = scene.add_box(
                    "/fused/imu",
                    color=(230, 120, 30),
                    dimensions=IMU_BOX_M,
                    position=FUSED_POSITION,
                )
                add_labelled_axes(scene, "/fused/imu/axes", AXES_M)
                self._handles["fused_label"] = scene.add_label(
                    "/fused/label",
                    "fused",
                    position=(FUSED_POSITION[0], FUSED_POSITION[1], FUSED_POSITION[2] + 0.1),
                )
            self._handles["fused"].wxyz = wxyz_tuple(R_world_imu)
            text = "fused" if error_deg is None else f"fused: {error_deg:.2f}° from the rig"
            if sigma_deg is not None:
                text += f" (1σ {sigma_deg:.2f}°)"
            self._handles["fused_label"].text = text

    def _level(self, T_base: np.ndarray) -> np.ndarray:
        """A base-frame pose in the scene's level root frame."""
        out = T_base.copy()
        if self._kin is not None:
            out[:3, :] = self._kin.R_level_base @ T_base[:3, :]
        return out

    def show_plan(self, config: RigConfig, poses: list[tuple[int, float, float]]) -> None:
        """Preview a plan: the IMU's axes at every planned (mount, q1, q2), faint and small."""
        kin = RigKinematics(config, self.geometry)
        wxyzs, positions = [], []
        for mount, q1, q2 in poses:
            _, T_tool = kin.link_transforms(q1, q2)
            T = self._level(T_tool @ mount_transform(config.mounts[mount]))
            wxyzs.append(wxyz_tuple(T[:3, :3]))
            positions.append(T[:3, 3])
        with self._lock:
            self.clear_plan_locked()
            if poses:
                self._handles["plan"] = self.server.scene.add_batched_axes(
                    "/plan",
                    np.array(wxyzs, dtype=float),
                    np.array(positions, dtype=float),
                    axes_length=0.025,
                    axes_radius=0.0015,
                )
            self.plan_poses = len(poses)

    def clear_plan(self) -> None:
        with self._lock:
            self.clear_plan_locked()

    def clear_plan_locked(self) -> None:
        handle = self._handles.pop("plan", None)
        if handle is not None:
            handle.remove()
        self.plan_poses = 0

    def tool_pose(self) -> tuple[tuple[float, float] | None, np.ndarray, np.ndarray]:
        """(joint angles shown, tool wxyz, tool position) as the scene holds them, at once."""
        with self._lock:
            handle = self._handles["tool"]
            return self.q_deg, np.asarray(handle.wxyz), np.asarray(handle.position)

    def close(self) -> None:
        self.server.stop()
