"""The signals panel, docked right: the whole-log strip, the model's band legend, the
segment's plots (one per channel and unit) and the channel checkboxes. A flat signal's row
gets a small y range around its value, and a row with no finite sample says "no data"
(`terrainlog.label_ui.signals.y_range`)."""

from __future__ import annotations

import contextlib
import html
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from terrainlog.label_ui.looks import UNLABELLED, hex_colour
from terrainlog.label_ui.page import CURSOR_SYNC
from terrainlog.label_ui.panels.base import Panel
from terrainlog.label_ui.queue import SegmentRow
from terrainlog.label_ui.signals import (
    AUTO,
    SIGNAL_PALETTE,
    PlotGroup,
    YRange,
    plot_groups,
    y_range,
)
from terrainlog.label_ui.views import SegmentWindow, strip_span

__all__ = [
    "DEFAULT_CHANNELS",
    "MIN_MARK_FRACTION",
    "PLOT_HEIGHT",
    "SIGNALS_PX",
    "SignalsPanel",
    "row_heights",
]

DEFAULT_CHANNELS = 2  # channels plotted when a log opens
SIGNALS_PX = 1000  # the plots panel, docked right: 62% of a 1600 px wide window
WINDOW = (1600, 1000)  # the window size assumed until the page reports its own
# The segment's plots are rows of one stacked plot sharing the x axis (only the last row
# draws its values and title; each row's title and legend sit on its top edge, page.py's
# ROW_CSS), sized so that every row fits the window's height below what is above them.
PLOT_HEIGHT = 165  # px: the tallest a row gets (a log of one or two plots)
MIN_ROW_PX = 44  # the least a row gets (a log of very many plots scrolls)
ROWS_TOP_PX = 262  # where the first row starts: tabs, the whole-log strip, the folder title
CONTACT_TOP_PX = 118  # and below them, for a contact: its review (accept, reject, readouts)
ROW_GAP_PX = 4  # a row's border and margin
X_AXIS_PX = 40  # the last row's x axis: values and title
BOTTOM_PX = 12  # kept free under the last row
LINE_PX = 24  # a line over the plots that only some segments have (model, disagreement)
STRIP_PX = 80  # the whole-log strip
MIN_MARK_FRACTION = 0.008  # the shown segment's mark on the whole-log strip: at least this
Y_AXIS_PX = 58  # every row's y axis is this wide, so the rows' plot areas line up
SMALL_FONT = "10px sans-serif"
NO_DATA = "no data"  # a row's title says so when its signal has no finite sample


def row_heights(count: int, window_height: int, contact: bool, lines: int = 0) -> list[int]:
    """The chart height of each of `count` rows in a window `window_height` px high, under
    `lines` lines of text over the plots: equal rows, the last one taller by the x axis it
    draws."""
    if count <= 0:
        return []
    top = ROWS_TOP_PX + (CONTACT_TOP_PX if contact else 0) + lines * LINE_PX
    free = window_height - top - BOTTOM_PX - X_AXIS_PX
    each = min(max(free // count - ROW_GAP_PX, MIN_ROW_PX), PLOT_HEIGHT)
    return [each] * (count - 1) + [each + X_AXIS_PX]


@dataclass
class Plot:
    fields: tuple[str, ...]
    handle: Any
    shape: tuple[int, bool]  # its height and whether it is the last row (draws the x axis)
    y: YRange = AUTO  # its y axis: automatic, a flat signal's range, or no data


class SignalsPanel(Panel):
    """The plots and the strip; what the page's sync element says of them (`x0`, the plot
    ids, the shading `span`, the model `band`) is read by the view when it publishes."""

    panel: Any
    overview_folder: Any
    strip_info: Any
    overview_plot: Any
    band_legend: Any
    plot_folder: Any
    channel_folder: Any

    def __init__(self, view: Any) -> None:
        super().__init__(view)
        self.plots: dict[str, Plot] = {}
        self.shown_channels: dict[str, bool] = {}
        self.channel_boxes: dict[str, Any] = {}
        self.strip_key: tuple[str, str] | None = None  # the log and channel the strip shows
        self.band_colour = ""  # the model band's colour in the plots ("" : no suggestion)
        self.band_confidence = 0.0  # the model band's height: the suggestion's confidence
        self.span: tuple[float, float] | None = None  # the plots' shading (plot seconds)
        self.x0 = 0.0
        self.offset = 0.0  # plot time minus clock time (s)
        self.window = WINDOW  # the page's window (width, height), as it last reported

    def build(self, above: Callable[[], None], below: Callable[[], None]) -> None:
        """The panel, docked right: most of the window; the 3D path is the smaller view
        left between it and the controls. `above` and `below`: what the panel shows over
        and under the plots."""
        gui = self.gui
        self.panel = gui.add_panel()
        with self.panel.add_tab("Signals"):
            self.overview_folder = gui.add_folder("Whole log")
            with self.overview_folder:
                self.strip_info = gui.add_markdown("")
                self.overview_plot = gui.add_uplot(  # the page draws the segment's mark
                    (np.array([0.0, 1.0]), np.full(2, np.nan)),
                    ({"label": "s"}, {"label": "signal", "stroke": "#1f77b4", "width": 1}),
                    scales={"x": {"time": False}},
                    axes=(
                        {"size": 24, "font": SMALL_FONT},
                        {"size": Y_AXIS_PX, "font": SMALL_FONT},
                    ),
                    legend={"show": False},
                    cursor={"drag": {"x": False, "y": False}},
                    height=STRIP_PX,
                )
            above()
            self.band_legend = gui.add_html("")
            self.plot_folder = gui.add_folder("Segment signals (drag across a plot: zoom all)")
            below()
        self.panel.dock_right()
        self.panel.set_width(SIGNALS_PX)

    def build_channels(self) -> None:
        self.channel_folder = self.gui.add_folder("Channels", expand_by_default=False)

    def resize(self, width: int) -> None:
        self.panel.set_width(width)

    # ---------------------------------------------------------------- what the page reads
    def plot_ids(self) -> list[str]:
        return [p.handle._impl.uuid for p in self.plots.values()]

    def strip_id(self) -> str:
        return str(self.overview_plot._impl.uuid)

    def strip_mark(self) -> tuple[float, float] | None:
        """The span the strip marks for the segment shown (seconds since the log's start)."""
        current = self.view.current
        if current is None:
            return None
        row = self.app.queue.row(current)
        log = self.app.views.log(row.log_id)
        low, high = row.start_index / log.rate_hz, row.end_index / log.rate_hz
        return strip_span(low, high, MIN_MARK_FRACTION * log.sample_count / log.rate_hz)

    # ---------------------------------------------------------------- channels
    def channels_for(self, row: SegmentRow) -> list[str]:
        available = self.app.views.channels(row.log_id)
        for i, channel in enumerate(available):
            if channel not in self.shown_channels:
                self.shown_channels[channel] = i < DEFAULT_CHANNELS
                with self.channel_folder:
                    box = self.gui.add_checkbox(channel, initial_value=self.shown_channels[channel])
                box.on_update(self._on_channel(channel))
                self.channel_boxes[channel] = box
        return [c for c in available if self.shown_channels.get(c)]

    def _on_channel(self, channel: str) -> Callable[[Any], None]:
        def toggled(_event: Any) -> None:
            view = self.view
            with view.lock:
                self.shown_channels[channel] = bool(self.channel_boxes[channel].value)
                if view.current is not None:
                    self.update_plots(self.app.queue.row(view.current))

        return toggled

    def groups(self, row: SegmentRow) -> list[PlotGroup]:
        log = self.app.views.log(row.log_id)
        channels = {
            name: (list(info.fields), list(info.units))
            for name, info in log.channels.items()
            if name != "source_label"
        }
        shown = self.channels_for(row)
        contact = row.kind == "contact"
        return plot_groups(
            channels,
            shown,
            member=row.member if contact else "",
            detector=row.detector if contact else "",
        )

    def window_of(self, row: SegmentRow, groups: list[PlotGroup]) -> SegmentWindow:
        wanted = list(dict.fromkeys(g.channel for g in groups))
        context = max(int(row.samples * self.app.context_fraction), 1)
        return self.app.views.window(row.log_id, row.start_index, row.end_index, wanted, context)

    def read_ahead(self, segment_id: str) -> None:
        """Read the window of the segment after `segment_id` now, so N finds it ready."""
        with contextlib.suppress(Exception):
            with self.view.lock:
                ids = self.view.queue_panel.ids
                if segment_id not in ids or len(ids) < 2:
                    return
                row = self.app.queue.row(ids[(ids.index(segment_id) + 1) % len(ids)])
                groups = self.groups(row)
            self.window_of(row, groups)

    # ---------------------------------------------------------------- the plots
    def update_plots(self, row: SegmentRow) -> None:
        groups = self.groups(row)
        window = self.window_of(row, groups)
        log = self.app.views.log(row.log_id)
        times = window.times_s
        self.offset = (float(times[0]) - window.first / log.rate_hz) if len(times) else 0.0
        low = row.start_index / log.rate_hz + self.offset
        high = row.end_index / log.rate_hz + self.offset
        self.span = (low, high)
        self._suggest(row)
        self.x0 = float(times[0]) if len(times) else 0.0
        keys = {g.key for g in groups}
        for key in list(self.plots):
            if key not in keys:
                self.plots.pop(key).handle.remove()
        # one line kept for the model's legend or a disagreement, whether shown or not: the
        # rows keep their shape from segment to segment (data in place, no new charts)
        heights = row_heights(len(groups), self.window[1], row.kind == "contact", lines=1)
        for order, group in enumerate(groups):
            fields, values = window.series.get(group.channel, ([], np.empty((0, len(times)))))
            rows = [fields.index(f) for f in group.fields if f in fields]
            chosen = values[rows] if rows else np.full((len(group.fields), len(times)), np.nan)
            if not np.isfinite(chosen).all():  # infinities too are drawn as gaps
                chosen = np.where(np.isfinite(chosen), chosen, np.nan)
            shape = (heights[order], order == len(groups) - 1)
            self._draw(group, order, shape, (times, *chosen), y_range(chosen))

    def _suggest(self, row: SegmentRow) -> None:
        """The model band of the plots for `row`: colour, height and the line above them."""
        suggestion = self.app.queue.suggestions.get(row.segment_id)
        if suggestion is None:
            self.band_colour, self.band_confidence = "", 0.0
            self.band_legend.content = ""
            return
        label, confidence = suggestion
        rgb = self.app.colours.get(label, UNLABELLED)
        self.band_colour = "rgba({},{},{},0.8)".format(*rgb)
        self.band_confidence = 0.5 if not math.isfinite(confidence) else max(confidence, 0.02)
        sure = "confidence unknown" if not math.isfinite(confidence) else f"{confidence:.2f}"
        self.band_legend.content = (
            f'<div style="font-size:0.85em">model suggests <span style="background:'
            f'{hex_colour(rgb)};color:white;padding:0 4px">{html.escape(label)}</span> ({sure}): '
            "the coloured strip along the segment's top, as tall as the confidence</div>"
        )

    def _draw(
        self,
        group: PlotGroup,
        order: int,
        shape: tuple[int, bool],
        data: tuple[Any, ...],
        y: YRange = AUTO,
    ) -> None:
        """Plot `group` as row `order` of `shape` (height, last row) with y axis `y`: new
        data into its chart when it has one with the same series, shape and y axis."""
        plot = self.plots.get(group.key)
        if plot is not None and (plot.fields, plot.shape, plot.y) == (group.labels, shape, y):
            plot.handle.data = data  # in place: the chart stays, its data changes
            return
        if plot is not None:
            plot.handle.remove()
        series = (
            {"label": "s"},
            *(
                {
                    "label": label,
                    "stroke": SIGNAL_PALETTE[i % len(SIGNAL_PALETTE)],
                    "width": 2 if group.defining else 1,
                }
                for i, label in enumerate(group.labels)
            ),
        )  # the segment and the model's strip: drawn by the page from the sync element
        height, last = shape
        x_axis: dict[str, Any] = (
            {"label": "s since the log's start", "size": 26, "labelSize": 14}
            if last
            else {"stroke": "rgba(0,0,0,0)", "size": 2, "ticks": {"show": False}}
        )  # every row draws the x grid; only the last its values and title
        y_axis: dict[str, Any] = {
            "label": group.unit,
            "size": Y_AXIS_PX,
            "labelSize": 12,
            "gap": 2,
            "font": SMALL_FONT,
            "labelFont": SMALL_FONT,
        }
        scales: dict[str, Any] = {"x": {"time": False}}
        if y.look != "auto":  # a fixed range: uPlot's own would be 0..100 for a flat zero
            scales["y"] = {"auto": False, "range": [y.low, y.high]}
        if y.look == "empty":  # no values on the axis: nothing there to read
            y_axis.update(stroke="rgba(0,0,0,0)", ticks={"show": False}, grid={"show": False})
        axes: Any = ({**x_axis, "font": SMALL_FONT, "labelFont": SMALL_FONT}, y_axis)
        with self.plot_folder:
            handle = self.gui.add_uplot(
                data,
                series,  # type: ignore[arg-type]
                title=group.key if y.look != "empty" else f"{group.key} · {NO_DATA}",
                scales=scales,
                axes=axes,
                legend={"live": False},
                cursor={
                    "drag": {"x": True, "y": False, "setScale": False},
                    "sync": {"key": CURSOR_SYNC},  # one crosshair across the plots
                },
                height=height,
                padding=(14, 8, 0, 0),
                order=order,
            )
        self.plots[group.key] = Plot(group.labels, handle, shape, y)

    def update_overview(self, row: SegmentRow) -> None:
        """The whole-log strip: the log's first plotted channel, sent once per log and
        channel (the page draws the segment's mark from the sync element)."""
        channels = self.channels_for(row) or self.app.views.channels(row.log_id)
        if not channels:
            return
        overview = self.app.views.overview(row.log_id, channels[0])
        with self.view.lock:
            if self.view.current != row.segment_id:
                return
            key = (row.log_id, overview.channel)
            if key == self.strip_key:
                return
            self.strip_key = key
            self.overview_plot.data = (overview.times_s, overview.values)
            # the whole log on x: viser would keep the placeholder's x range otherwise
            self.overview_plot.scales = {
                "x": {"time": False, "range": [0.0, float(overview.duration_s)]}
            }
            self.strip_info.content = (
                f"{row.log_name}: {overview.channel}/{overview.field}, "
                f"{overview.duration_s:.1f} s · click: open the segment there · "
                "drag: select a span"
            )
