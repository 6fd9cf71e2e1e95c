"""What every panel of a page has: its view (the page's one lock, its current segment, the
one place that decides what a change of labels redraws), the server and the page's GUI."""

from __future__ import annotations

from typing import TYPE_CHECKING

import viser

if TYPE_CHECKING:
    from terrainlog.label_ui.app import LabelApp
    from terrainlog.label_ui.view import ClientView

__all__ = ["Panel"]


class Panel:
    """A part of one browser's page: it owns its GUI handles and its state, and is called
    only by its view, on the view's thread, with the view's lock held (never from another
    view's thread: see the deadlock rule at the top of app.py)."""

    def __init__(self, view: ClientView) -> None:
        self.view = view

    @property
    def app(self) -> LabelApp:
        return self.view.app

    @property
    def gui(self) -> viser.GuiApi:
        return self.view.client.gui
