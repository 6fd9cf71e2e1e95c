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
        self.markers: dict[str, Any] = {}  # segment id -> its marker's handle
        self.marker_looks: dict[str, Look] = {}
        # handles are kept across logs (moved, recoloured; spare ones hidden): removing and
        # adding 120 of them on a log change held the view's lock for 0.1 to 1 s
        self._spare: list[Any] = []
        self._marker_segment: dict[str, str | None] = {}  # handle name -> segment shown
        self._handle_looks: dict[str, Look] = {}  # handle name -> what it was last sent
        self._log_rows: tuple[int, dict[str, _LogRows]] = (0, {})  # by queue length, log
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
        path = self.app.views.cached_path(row.log_id)
        if path is None:
            self.app.background.submit(self._later, row)
            return
        if self.marker_log != row.log_id:
            for segment_id in list(self.markers):
                self._free(segment_id)
            self.marker_log = row.log_id
        log_rows = self._rows_of(row.log_id)
        wanted = log_rows.near(
            row, self.view.queue_panel.detector_filter.value == "all", self.app.queue.twins
        )
        keep = {log_rows.rows[i].segment_id for i in wanted}
        for segment_id in list(self.markers):
            if segment_id not in keep:
                self._free(segment_id)
        for i in wanted:
            r = log_rows.rows[i]
            if r.segment_id not in self.markers:
                x, y = path.at((r.start_index + r.end_index) / 2)
                self._place(r.segment_id, (x, y, 0.0))
        for marker in self._spare:
            if marker.visible:
                marker.visible = False  # fewer segments than markers: the rest hidden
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

    def _free(self, segment_id: str) -> None:
        """`segment_id`'s marker goes spare (kept for the next segment that needs one)."""
        marker = self.markers.pop(segment_id)
        self.marker_looks.pop(segment_id, None)
        self._marker_segment[marker.name] = None
        self._spare.append(marker)

    def _place(self, segment_id: str, position: tuple[float, float, float]) -> None:
        """A marker for `segment_id` at `position`: a spare one moved, else a new one."""
        if self._spare:
            marker = self._spare.pop()
            marker.position = position
            if not marker.visible:
                marker.visible = True
        else:
            name = f"/markers/{len(self._marker_segment)}"
            marker = self.view.client.scene.add_icosphere(
                name,
                radius=0.04,
                subdivisions=MARKER_SUBDIVISIONS,
                color=UNLABELLED,
                position=position,
                cast_shadow=False,
                receive_shadow=False,
            )
            marker.on_click(self._on_marker(name))
            self._handle_looks[name] = (UNLABELLED, 1.0)
        self._marker_segment[marker.name] = segment_id
        self.markers[segment_id] = marker

    def _rows_of(self, log_id: str) -> _LogRows:
        """`log_id`'s rows by start, sorted once per log and change of the queue's rows."""
        if self._log_rows[0] != len(self.app.queue):  # rows added: every log's again
            self._log_rows = (len(self.app.queue), {})
        logs = self._log_rows[1]
        if log_id not in logs:
            logs[log_id] = _LogRows(self.app.queue.of_log(log_id))
        return logs[log_id]

    def _on_marker(self, name: str) -> Callable[[Any], None]:
        def clicked(_event: Any) -> None:
            view = self.view
            with view.lock:
                segment_id = self._marker_segment.get(name)
                if segment_id is None:
                    return  # a spare marker, hidden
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
            if self._handle_looks.get(marker.name) != look:
                marker.color, marker.scale = look
                self._handle_looks[marker.name] = look
            self.marker_looks[segment_id] = look
        path = self.app.views.cached_path(row.log_id)
        if path is None or len(path.xy) < 2:
            return
        state = (row.log_id, queue.labels_version, len(queue))
        if state == self._path_state:
            return  # neither the log nor its labels changed: the path's colours stand
        self._path_state = state
        labels = queue.labels
        log_rows = self._rows_of(row.log_id)
        rows, starts, ends = log_rows.rows, log_rows.starts, log_rows.ends
        drawn = np.unique(np.linspace(0, len(path.xy) - 1, PATH_SEGMENTS + 1).astype(np.int64))
        indices = path.indices[drawn]
        which = np.searchsorted(starts, indices[:-1], side="right") - 1
        covered = (which >= 0) & (indices[:-1] < ends[np.maximum(which, 0)])
        colours = np.tile(np.array(UNLABELLED, dtype=np.uint8), (len(which), 1))
        for at in np.flatnonzero(covered):  # only the drawn points' rows (not the whole log's)
            label = labels.get(rows[which[at]].segment_id, "")
            colours[at] = self.app.colours.get(label, UNLABELLED)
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


class _LogRows:
    """A log's rows sorted by start (stable: the base order among equal starts), with their
    starts and ends as arrays."""

    def __init__(self, rows: list[SegmentRow]) -> None:
        starts = np.array([r.start_index for r in rows], dtype=np.int64)
        order = np.argsort(starts, kind="stable")
        self.rows = [rows[i] for i in order]
        self.starts = starts[order]
        self.ends = np.array([r.end_index for r in self.rows], dtype=np.int64)
        self._ids: list[str] = [r.segment_id for r in self.rows]
        self._not_twin: np.ndarray[Any, np.dtype[np.bool_]] | None = None  # made once

    def near(self, row: SegmentRow, every: bool, twins: set[str]) -> list[int]:
        """Indices of the `MAX_MARKERS` rows nearest `row` by start, `row` among them; with
        `every` (every detector shown), a stance two detectors found is one marker, as in
        the queue (its twins left out)."""
        distance = np.abs(self.starts - row.start_index).astype(np.float64)
        if every and twins:
            if self._not_twin is None:
                self._not_twin = np.array([s not in twins for s in self._ids], dtype=np.bool_)
            distance[~self._not_twin] = np.inf
        with contextlib.suppress(ValueError):
            distance[self._ids.index(row.segment_id)] = -1.0  # the shown one: always
        count = min(MAX_MARKERS, int(np.count_nonzero(np.isfinite(distance))))
        if count == 0:
            return []
        nearest = np.argpartition(distance, count - 1)[:count]
        return [int(i) for i in nearest]
