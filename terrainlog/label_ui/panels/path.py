"""The path panel: the robot's path in the 3D view, coloured by label, with a clickable
marker per segment around the one shown; it follows the page once the page stays on a
segment (`SCENE_PAUSE_S`)."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from terrainlog.label_ui.looks import UNLABELLED, suggestion_colour
from terrainlog.label_ui.panels.base import Panel
from terrainlog.label_ui.queue import SegmentRow

__all__ = ["MAX_MARKERS", "PATH_PX", "SCENE_PAUSE_S", "SUGGESTED_SCALE", "PathPanel"]

# The 3D path's width between the controls and the signals, by the mode the labeller chose
# (page.PATH_MODES; the page remembers the choice in its browser's localStorage).
PATH_PX = {"collapsed": 0, "normal": 200, "wide": 560}  # collapsed: as narrow as viser lets
MODE_NAMES = {"collapsed": "collapse", "normal": "normal", "wide": "widen"}

MAX_MARKERS = 120  # clickable markers around the current segment
PATH_SEGMENTS = 250  # the path is drawn as this many segments at most: a software-rendered
# frame of a 2000-segment path took 60 to 80 ms, blocking the page (1 frame a second at rest)
MARKER_SUBDIVISIONS = 1  # 80 faces a marker (viser's default, 3, is 1280): a light 3D view
SCENE_PAUSE_S = 0.3  # the 3D view follows a segment the page has stayed on this long
CAMERA_KEEP_M = 0.8  # the camera moves only when the segment is farther than this
SUGGESTED_SCALE = 0.7  # markers of segments only the model labelled are this much smaller

Look = tuple[tuple[int, int, int], float]


class PathPanel(Panel):
    """The 3D path and its markers."""

    def __init__(self, view: Any) -> None:
        super().__init__(view)
        self.markers: dict[str, Any] = {}
        self.marker_looks: dict[str, Look] = {}
        self.marker_log: str | None = None
        self.pending: SegmentRow | None = None  # the path's update, after the plots
        self.shows = 0  # segments shown so far (the 3D view follows the latest, after a pause)
        self._path_key: tuple[str, bytes] | None = None
        self._path_state: tuple[str, int | None, int] | None = None  # what coloured the path
        self._looking_at: tuple[float, float, str] | None = None
        self.mode = "normal"
        self.control: Any = None

    def build_control(self) -> None:
        """The line that hides, narrows or widens the 3D path (the page's script handles
        a click: it remembers the choice and reports it with the window's size)."""
        self.control = self.gui.add_html(self._control_html())

    def _control_html(self) -> str:
        links = " · ".join(
            f'<a href="#" data-tl-path="{mode}" style="cursor:pointer;'
            f'{"font-weight:700;text-decoration:none" if mode == self.mode else ""}">'
            f"{name}</a>"
            for mode, name in MODE_NAMES.items()
        )
        return f'<div class="tl-path-modes" style="font-size:0.85em">3D path: {links}</div>'

    def set_mode(self, mode: str) -> int:
        """Show the path as `mode` chose; the path's width in px."""
        if mode in PATH_PX and mode != self.mode:
            self.mode = mode
            self.control.content = self._control_html()
        return PATH_PX[self.mode]

    def build(self) -> None:
        scene = self.view.client.scene
        scene.set_up_direction("+z")
        # no shadow passes: a software-rendered frame of the path costs a tenth as much
        scene.configure_default_lights(cast_shadow=False)

    def drawn(self) -> None:
        """The page drew the plots: the path follows the segment they show, after a pause."""
        row, self.pending = self.pending, None
        if row is not None and row.segment_id == self.view.current:
            self._after_pause(row)

    def _after_pause(self, row: SegmentRow) -> None:
        """Move the 3D view to `row` once the page has stayed on it `SCENE_PAUSE_S`: each
        change of the scene makes viser's page render it for a quarter of a second (in
        software WebGL, frames that hold up the page), so while a labeller flips through
        segments the path waits, and follows as soon as they stop on one."""
        timer = threading.Timer(SCENE_PAUSE_S, self._if_still, args=(row, self.shows))
        timer.daemon = True
        timer.start()

    def _if_still(self, row: SegmentRow, shows: int) -> None:
        view = self.view
        if view not in self.app.clients():
            return  # the browser left meanwhile
        with contextlib.suppress(Exception), view.lock:  # suppress: one leaving just now
            if view.current == row.segment_id and self.shows == shows:
                self.update(row)

    def _later(self, row: SegmentRow) -> None:
        """The path of a log seen the first time: computed off the switch, drawn after."""
        with contextlib.suppress(Exception):
            self.app.views.path(row.log_id)
            with self.view.lock:
                if self.view.current == row.segment_id:
                    self.update(row)

    def update(self, row: SegmentRow) -> None:
        client = self.view.client
        scene = client.scene
        path = self.app.views.cached_path(row.log_id)
        if path is None:
            self.app.background.submit(self._later, row)
            return
        if self.marker_log != row.log_id:
            for marker in self.markers.values():
                marker.remove()
            self.markers.clear()
            self.marker_looks.clear()
            self.marker_log = row.log_id
        queue = self.app.queue
        every = self.view.queue_panel.detector_filter.value == "all"
        rows = [  # a stance two detectors found: one marker, as in the queue
            r
            for r in queue.of_log(row.log_id)
            if not (every and r.segment_id in queue.twins) or r.segment_id == row.segment_id
        ]
        near = sorted(rows, key=lambda r: abs(r.start_index - row.start_index))[:MAX_MARKERS]
        keep = {r.segment_id for r in near}
        for segment_id in list(self.markers):
            if segment_id not in keep:
                self.markers.pop(segment_id).remove()
                self.marker_looks.pop(segment_id, None)
        for r in near:
            if r.segment_id not in self.markers:
                x, y = path.at((r.start_index + r.end_index) / 2)
                marker = scene.add_icosphere(
                    f"/markers/{r.segment_id}",
                    radius=0.04,
                    subdivisions=MARKER_SUBDIVISIONS,
                    color=UNLABELLED,
                    position=(x, y, 0.0),
                    cast_shadow=False,
                    receive_shadow=False,
                )
                marker.on_click(self._on_marker(r.segment_id))
                self.markers[r.segment_id] = marker
        self.colour(row)
        x, y = path.at((row.start_index + row.end_index) / 2)
        if (
            self._looking_at is not None
            and np.hypot(x - self._looking_at[0], y - self._looking_at[1]) < CAMERA_KEEP_M
            and self._looking_at[2] == row.log_id
        ):
            return  # the segment is near what the camera shows: no jump
        self._looking_at = (x, y, row.log_id)
        client.camera.position = (x - 1.0, y - 1.0, 1.5)
        client.camera.look_at = (x, y, 0.0)

    def _on_marker(self, segment_id: str) -> Callable[[Any], None]:
        def clicked(_event: Any) -> None:
            view = self.view
            with view.lock:
                if segment_id not in view.queue_panel.ids:
                    view.queue_panel.ids.append(segment_id)
                view.show(segment_id)

        return clicked

    def marker_look(self, segment_id: str, shown: bool) -> Look:
        """(colour, scale) of a segment's marker: its label's colour; else, pale and small,
        the model's suggestion; else grey. The shown segment's marker is large."""
        queue = self.app.queue
        label = queue.labels.get(segment_id)
        suggestion = queue.suggestions.get(segment_id)
        if label:
            colour, scale = self.app.colours.get(label, UNLABELLED), 1.0
        elif suggestion is not None and suggestion[0] in self.app.colours:
            colour = suggestion_colour(self.app.colours[suggestion[0]], suggestion[1])
            scale = SUGGESTED_SCALE
        else:
            colour, scale = UNLABELLED, 1.0
        return colour, 2.5 if shown else scale

    def colour(self, row: SegmentRow) -> None:
        """Colour markers and path by label; only what changed is sent to the browser."""
        queue = self.app.queue
        for segment_id, marker in self.markers.items():
            look = self.marker_look(segment_id, segment_id == row.segment_id)
            if self.marker_looks.get(segment_id) != look:
                marker.color, marker.scale = look
                self.marker_looks[segment_id] = look
        path = self.app.views.cached_path(row.log_id)
        if path is None or len(path.xy) < 2:
            return
        state = (row.log_id, queue.labels_version, len(queue))
        if state == self._path_state:
            return  # neither the log nor its labels changed: the path's colours stand
        self._path_state = state
        labels = queue.labels
        rows = sorted(queue.of_log(row.log_id), key=lambda r: r.start_index)
        starts = np.array([r.start_index for r in rows])
        ends = np.array([r.end_index for r in rows])
        palette = [self.app.colours.get(labels.get(r.segment_id, ""), UNLABELLED) for r in rows]
        drawn = np.unique(np.linspace(0, len(path.xy) - 1, PATH_SEGMENTS + 1).astype(np.int64))
        indices = path.indices[drawn]
        which = np.searchsorted(starts, indices[:-1], side="right") - 1
        covered = (which >= 0) & (indices[:-1] < ends[np.maximum(which, 0)])
        table = np.array([*palette, UNLABELLED], dtype=np.uint8)  # last row: not covered
        colours = table[np.where(covered, which, len(palette))]
        key = (row.log_id, colours.tobytes())
        if key == self._path_key:
            return
        self._path_key = key
        xy = path.xy[drawn]
        points = np.column_stack([xy, np.zeros(len(xy))]).astype(np.float32)
        self.view.client.scene.add_line_segments(
            "/path",
            points=np.stack([points[:-1], points[1:]], axis=1),
            colors=np.stack([colours, colours], axis=1),
            thickness=3.0,
            thickness_units="screen",
        )
