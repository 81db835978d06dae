"""A matplotlib view of the arena like the Robotarium's figure: arena, robots, headings, obstacles.

``Renderer(show=True)`` opens an interactive pyplot window; ``Renderer(show=False)`` builds a
plain :class:`matplotlib.figure.Figure` on the Agg canvas (no pyplot, no display) that scripts can
still draw on and save.  Robots, headings, obstacles and the sheet overlay are single collections
updated in place (no per-robot artists).
"""

from __future__ import annotations

import numpy as np

from robot_models.unicycle import BOUNDARIES, ROBOT_DIAMETER

__all__ = ["Renderer"]

_GOLD = "#FFD700"


class Renderer:
    """Figure, axes and the artists of one Robotarium.

    Parameters
    ----------
    poses : (3, N) array
        Initial poses [m, m, rad].
    obstacles : list of ``(center (2,), velocity (2,), radius)``
        Obstacle states at t = 0.
    show : bool
        Interactive window (pyplot) or a headless Agg figure.
    boundaries : (4,) sequence
        ``(x_min, y_min, width, height)`` [m].
    """

    def __init__(
        self,
        poses: np.ndarray,
        obstacles=(),
        *,
        show: bool = False,
        boundaries=BOUNDARIES,
        show_arena_boundaries: bool = True,
        show_robot_patches: bool = True,
        show_obstacles: bool = True,
    ) -> None:
        from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection
        from matplotlib.patches import Rectangle

        self.show = bool(show)
        if self.show:
            import matplotlib.pyplot as plt

            self.figure, self.axes = plt.subplots()
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.figure = Figure()
            FigureCanvasAgg(self.figure)
            self.axes = self.figure.add_subplot()
        ax = self.axes
        x0, y0, w, h = (float(b) for b in boundaries)
        ax.set_axis_off()
        ax.set_aspect("equal")
        ax.set_xlim(x0 - 0.1, x0 + w + 0.1)
        ax.set_ylim(y0 - 0.1, y0 + h + 0.1)
        if show_arena_boundaries:
            self.boundary_patch = ax.add_patch(Rectangle((x0, y0), w, h, fill=False))
        n = poses.shape[1]
        d = np.full(n, ROBOT_DIAMETER)
        self._robots = EllipseCollection(
            d,
            d,
            np.zeros(n),
            units="xy",
            offsets=poses[:2].T,
            offset_transform=ax.transData,
            facecolors=_GOLD,
            edgecolors="k",
            zorder=3,
        )
        ax.add_collection(self._robots)
        self._headings = LineCollection(self._heading_segments(poses), colors="k", zorder=4)
        ax.add_collection(self._headings)
        self._robots.set_visible(show_robot_patches)
        self._headings.set_visible(show_robot_patches)
        self._obstacles = None
        if obstacles:
            centres = np.array([o[0] for o in obstacles], dtype=float)
            diam = 2 * np.array([o[2] for o in obstacles], dtype=float)
            self._obstacles = EllipseCollection(
                diam,
                diam,
                np.zeros(len(diam)),
                units="xy",
                offsets=centres,
                offset_transform=ax.transData,
                facecolors="0.6",
                edgecolors="k",
                zorder=2,
            )
            ax.add_collection(self._obstacles)
            self._obstacles.set_visible(show_obstacles)
        self._sheet = PolyCollection(
            [],
            facecolors=(0.2, 0.4, 0.9, 0.35),
            edgecolors=(0.1, 0.2, 0.6, 0.6),
            linewidths=0.3,
            zorder=1,
        )
        ax.add_collection(self._sheet)
        if self.show:
            import matplotlib.pyplot as plt

            plt.ion()
            plt.show(block=False)
            self.figure.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=1.0)

    @staticmethod
    def _heading_segments(poses: np.ndarray) -> np.ndarray:
        tip = poses[:2] + (ROBOT_DIAMETER / 2) * np.vstack((np.cos(poses[2]), np.sin(poses[2])))
        return np.stack((poses[:2].T, tip.T), axis=1)

    def update(self, poses: np.ndarray, obstacles=()) -> None:
        """Move the robots (3, N) and obstacles; redraw when the window is shown."""
        self._robots.set_offsets(poses[:2].T)
        self._headings.set_segments(self._heading_segments(poses))
        if self._obstacles is not None and obstacles:
            self._obstacles.set_offsets(np.array([o[0] for o in obstacles], dtype=float))
        if self.show:
            self.figure.canvas.draw_idle()
            self.figure.canvas.flush_events()

    def draw_sheet(self, nodes: np.ndarray, triangles: np.ndarray) -> None:
        """Overlay the sheet: nodes (3, M) [m] (their xy projection), triangles (T, 3) indices."""
        self._sheet.set_verts(nodes[:2].T[triangles])
