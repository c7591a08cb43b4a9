"""The scene of one step drawn on a matplotlib Axes: obstacles, sensor trails and views, targets.

Shared by the plots of `mtd experiments` and `mtd report` and the learning
environment's `render()`; it draws on the Axes it is given and imports no
plotting back end.
"""

from . import geometry


def draw_scene(ax, area, fov, obstacles, trails, targets, title):
    for seg in obstacles:
        ax.plot([seg[0], seg[2]], [seg[1], seg[3]], color='black', lw=2.5)
    for i in range(trails.shape[1]):
        ax.plot(trails[:, i, 0], trails[:, i, 1], lw=1.0)
        ax.plot(trails[-1, i, 0], trails[-1, i, 1], 's', ms=6, color='tab:blue')
        region = geometry.visible_region(trails[-1, i], fov, obstacles)
        for poly in getattr(region, 'geoms', [region]):
            ax.fill(*poly.exterior.xy, color='tab:blue', alpha=0.15, lw=0)
    if len(targets):
        ax.plot(targets[:, 1], targets[:, 2], 'o', ms=3, color='tab:red')
    ax.set_xlim(0, area)
    ax.set_ylim(0, area)
    ax.set_aspect('equal')
    ax.set_title(title, fontsize=9)
