"""Top-down rendering with pygame (imported lazily; install the ``render`` extra).

The frame, centred on the UAV and zoomed to its camera footprint, shows a 1 m grid, the
arena walls, the obstacles, each UGV (disc, heading tick, id, and its point B), the
formation circle of radius R about the UGVs' centroid, the camera footprint and the UAV (a triangle pointing along its yaw, with its
height), plus an inset of what the camera sees: the anonymous detections of the current
frame (white) over the true projections (green rings). Rendering reads the simulator
but never feeds observations. ``SDL_VIDEODRIVER=dummy`` works headless; ``rgb_array``
frames are (H, W, 3) uint8.
"""

from __future__ import annotations

import numpy as np

from .._optional import import_optional

__all__ = ["Renderer"]

_COLORS = [
    (230, 25, 75),
    (60, 180, 75),
    (255, 225, 25),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (210, 245, 60),
    (250, 190, 212),
]


class Renderer:
    """Draws frames of an env core (module docstring)."""

    def __init__(
        self, config, human: bool = False, size_px: int = 640, view_m: float | None = None
    ):
        self.pygame = import_optional("pygame", "render")
        self.config = config
        self.human = human
        self.size = int(size_px)
        self.fixed_view_m = None if view_m is None else float(view_m)
        self.view_m = 3.0
        self.window = None
        self.clock = None
        self.pygame.init()
        self.font = self.pygame.font.Font(None, 16)
        self.surface = self.pygame.Surface((self.size, self.size))

    def _to_px(self, centre, pts) -> np.ndarray:
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        scale = self.size / (2.0 * self.view_m)
        x = (pts[:, 0] - centre[0]) * scale + self.size / 2
        y = self.size / 2 - (pts[:, 1] - centre[1]) * scale
        return np.stack([x, y], axis=1)

    def draw(self, core) -> np.ndarray:
        pg = self.pygame
        surf = self.surface
        sim = core.sim
        uav_pos = sim.uav.position
        centre = uav_pos[:2]  # the view follows the UAV and zooms with its footprint
        try:
            footprint = sim.camera.footprint(uav_pos, sim.uav.rotation)
            reach = float(np.max(np.abs(footprint - centre)))
        except ValueError:
            footprint, reach = None, 3.0
        self.view_m = self.fixed_view_m or float(np.clip(1.25 * reach, 1.5, 50.0))
        scale = self.size / (2.0 * self.view_m)
        surf.fill((245, 245, 240))
        step = 1.0 if self.view_m < 8 else 5.0  # grid lines, metres
        for g in np.arange(
            np.floor((centre[0] - self.view_m) / step) * step, centre[0] + self.view_m, step
        ):
            x = self._to_px(centre, (g, 0.0))[0, 0]
            pg.draw.line(surf, (225, 225, 220), (x, 0), (x, self.size))
        for g in np.arange(
            np.floor((centre[1] - self.view_m) / step) * step, centre[1] + self.view_m, step
        ):
            y = self._to_px(centre, (0.0, g))[0, 1]
            pg.draw.line(surf, (225, 225, 220), (0, y), (self.size, y))
        a = self.config.sim.world.arena_half_size_m
        arena = self._to_px(centre, [(-a, -a), (a, -a), (a, a), (-a, a)])
        pg.draw.polygon(surf, (40, 40, 40), arena.tolist(), 2)
        for ob in sim.ground.obstacles:
            if hasattr(ob, "radius"):
                c = self._to_px(centre, ob.center)[0]
                pg.draw.circle(surf, (120, 120, 120), c.tolist(), max(1, int(ob.radius * scale)))
            else:
                pg.draw.polygon(surf, (120, 120, 120), self._to_px(centre, ob.vertices).tolist())
        if footprint is not None:
            pg.draw.polygon(surf, (0, 90, 200), self._to_px(centre, footprint).tolist(), 2)
        poses = sim.ground.poses
        pts_b = sim.ground.point_positions
        ring = self._to_px(centre, pts_b.mean(axis=0))[0]  # the formation circle, radius R
        pg.draw.circle(
            surf,
            (170, 170, 170),
            ring.tolist(),
            max(1, int(self.config.formation_radius_m * scale)),
            1,
        )
        r_px = max(2, int(self.config.sim.ugv.radius_m * scale))
        for k in range(poses.shape[0]):
            col = _COLORS[k % len(_COLORS)]
            c = self._to_px(centre, poses[k, :2])[0]
            pg.draw.circle(surf, col, c.tolist(), r_px)
            tip = self._to_px(
                centre,
                poses[k, :2]
                + 1.2
                * self.config.sim.ugv.radius_m
                * np.array([np.cos(poses[k, 2]), np.sin(poses[k, 2])]),
            )[0]
            pg.draw.line(surf, (0, 0, 0), c.tolist(), tip.tolist(), 2)
            b = self._to_px(centre, pts_b[k])[0]
            pg.draw.circle(surf, (0, 0, 0), b.tolist(), 2)
            surf.blit(self.font.render(str(k), True, (0, 0, 0)), (c[0] + r_px, c[1] - r_px))
        yaw = float(sim.uav.attitude[2])
        u = self._to_px(centre, uav_pos[:2])[0]
        tri = [
            u + 14 * np.array([np.cos(yaw), -np.sin(yaw)]),
            u + 8 * np.array([np.cos(yaw + 2.5), -np.sin(yaw + 2.5)]),
            u + 8 * np.array([np.cos(yaw - 2.5), -np.sin(yaw - 2.5)]),
        ]
        pg.draw.polygon(surf, (0, 60, 160), [t.tolist() for t in tri])
        text = f"t = {sim.time_s:5.1f} s   h = {uav_pos[2]:4.2f} m   in view {core.metrics['ugvs_in_fov']}/{core.n}"
        surf.blit(self.font.render(text, True, (0, 0, 0)), (8, 8))
        self._draw_inset(core)
        frame = np.transpose(pg.surfarray.array3d(surf), (1, 0, 2)).copy()
        if self.human:
            if self.window is None:
                pg.display.init()
                self.window = pg.display.set_mode((self.size, self.size))
                self.clock = pg.time.Clock()
            self.window.blit(surf, (0, 0))
            pg.event.pump()
            pg.display.flip()
            self.clock.tick(self.config.sim.camera.rate_hz)
        return frame

    def _draw_inset(self, core) -> None:
        pg = self.pygame
        cam = self.config.sim.camera
        w = self.size // 3
        h = int(w * cam.height_px / cam.width_px)
        x0, y0 = self.size - w - 8, self.size - h - 8
        pg.draw.rect(self.surface, (20, 20, 20), (x0, y0, w, h))
        sx, sy = w / cam.width_px, h / cam.height_px
        s_true = core.true_features
        pix = core.camera.features_to_pixels(s_true)
        for p in pix[core.true_visible]:
            pg.draw.circle(self.surface, (60, 200, 90), (x0 + p[0] * sx, y0 + p[1] * sy), 5, 1)
        for p in core.frame.detections.pixels:
            pg.draw.circle(self.surface, (255, 255, 255), (x0 + p[0] * sx, y0 + p[1] * sy), 2)
        pg.draw.rect(self.surface, (200, 200, 200), (x0, y0, w, h), 1)
        self.surface.blit(self.font.render("camera", True, (220, 220, 220)), (x0 + 4, y0 + 2))

    def close(self) -> None:
        if self.window is not None:
            self.pygame.display.quit()
            self.window = None
