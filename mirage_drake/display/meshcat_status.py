"""MeshcatStatusBoard: the prompt and the live state as a sign in the Meshcat scene.

Drake's Meshcat has no text or HTML overlay API (its only text is the control panel's button
and slider labels, and the panel opens collapsed). A sign *in the scene* needs no panel, and is
the one thing that a headset in Drake's WebXR mode shows too: so the board is a textured quad
(an OBJ with an MTL whose ``map_Kd`` is a grey PNG of the text, drawn with OpenCV), placed
beyond the workspace and turned to face the operator's eyes (``camera.eye_position``).

Redrawing costs about 6 ms on a loaded 2-core machine (the text drawn and encoded as a
1024 x 272 grey PNG of about 30 kB, and one ``SetObject`` over Meshcat's websocket): the board
is redrawn only when its text changes, and its callers do that from the wall-clock loop about
5 times a second, never from a control tick.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence

import cv2
import numpy as np
from pydrake.geometry import Mesh, Meshcat
from pydrake.math import RigidTransform, RotationMatrix

from mirage_drake.display.status_line import TeleopStatusLine
from mirage_drake.scenario import Scenario

BOARD_PATH = "/mirage/status_board"
BOARD_WIDTH_M = 1.2  # m, the sign's width in the scene (its height follows the image).
BOARD_PIXELS = (1024, 272)  # (width, height) of the text image: five lines.
BOARD_DISTANCE_M = 0.75  # m beyond the workspace's middle, away from the operator.
BOARD_HEIGHT_M = 0.55  # m above the table top (its centre).
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_LINE_PIXELS = 52  # One line's height in the image.
_BACKGROUND = 30  # Grey level: dark, so white text reads in the bright scene.
_PROMPT_BAND = 85  # The prompt's line stands out on a lighter band.
_TEXT = 250


def BoardPose(scenario: Scenario) -> RigidTransform:
    """Where the board stands (the robot base frame R = Meshcat's world): beyond the middle of
    the workspace as the operator sees it, raised, its face (+z of the quad) toward the eyes and
    its rows of text level."""
    eye = np.asarray(scenario.camera.eye_position, dtype=float)
    target = np.asarray(scenario.camera.target_position, dtype=float)
    away = target[:2] - eye[:2]
    away /= np.linalg.norm(away)
    centre = np.array([*(target[:2] + BOARD_DISTANCE_M * away), BOARD_HEIGHT_M])
    normal = (eye - centre) / np.linalg.norm(eye - centre)
    right = np.cross(-normal, [0.0, 0.0, 1.0])  # The reader's right: forward x up.
    right /= np.linalg.norm(right)
    return RigidTransform(RotationMatrix(np.column_stack([right, np.cross(normal, right),
                                                          normal])), centre)


def RenderBoardImage(lines: Sequence[str], size: tuple[int, int] = BOARD_PIXELS) -> np.ndarray:
    """The board's text as a grey image (one channel: a third of the PNG of a colour one, and
    quicker to draw and encode): the first line (the prompt) on a lighter band, each line shrunk
    to fit the width."""
    width, height = size
    image = np.full((height, width), _BACKGROUND, dtype=np.uint8)
    image[:_LINE_PIXELS] = _PROMPT_BAND
    y = 0
    for i, line in enumerate(lines):
        y += _LINE_PIXELS
        if y > height:
            break
        scale, thickness = (1.2, 2) if i == 0 else (1.1, 2)
        text_width = cv2.getTextSize(line, _FONT, scale, thickness)[0][0]
        if text_width > width - 24:  # The stroke does not shrink with the scale: spare 5%.
            scale *= 0.95 * (width - 24) / text_width
        cv2.putText(image, line, (12, y - 14), _FONT, scale, _TEXT, thickness, cv2.LINE_AA)
    return image


class MeshcatStatusBoard:
    """A sign in the Meshcat scene showing a few lines of text (the prompt first).

    Args:
        meshcat: The page to draw into.
        scenario: Places the board (``camera.eye_position`` and ``target_position``).
        path: The Meshcat path of the board.
    """

    def __init__(self, meshcat: Meshcat, scenario: Scenario, path: str = BOARD_PATH):
        self._meshcat = meshcat
        self._path = path
        self._shown: tuple[str, ...] | None = None
        self._directory = tempfile.TemporaryDirectory(prefix="mirage_board_")
        width, height = BOARD_PIXELS
        half_w, half_h = 0.5 * BOARD_WIDTH_M, 0.5 * BOARD_WIDTH_M * height / width
        obj = os.path.join(self._directory.name, "board.obj")
        with open(obj, "w") as f:
            f.write("mtllib board.mtl\nusemtl board\n"
                    f"v {-half_w} {-half_h} 0\nv {half_w} {-half_h} 0\n"
                    f"v {half_w} {half_h} 0\nv {-half_w} {half_h} 0\n"
                    "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
                    "f 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n")
        with open(os.path.join(self._directory.name, "board.mtl"), "w") as f:
            f.write("newmtl board\nKd 1 1 1\nmap_Kd board.png\n")
        self._obj = obj
        meshcat.SetTransform(path, BoardPose(scenario))

    def Show(self, lines: Sequence[str]) -> None:
        """Redraws the board with ``lines`` (nothing is sent when they are unchanged)."""
        lines = tuple(lines)
        if lines == self._shown:
            return
        png = os.path.join(self._directory.name, "board.png")
        cv2.imwrite(png, RenderBoardImage(lines))
        # The mesh is read (and its texture embedded) when set, so the files can be rewritten.
        # The viewer draws on its next message after the texture decodes (the next board
        # update or the visualizer's next pose), so a change shows within one redraw.
        self._meshcat.SetObject(self._path + "/sign", Mesh(self._obj))
        self._shown = lines

    def Delete(self) -> None:
        """Removes the board from the scene."""
        self._meshcat.Delete(self._path)
        self._shown = None


class KeyPressCounter:
    """Counts the key presses that reached Drake from the Meshcat page (its buttons' clicks
    since this counter was made): the sign that the keys arrive.

    Args:
        meshcat: The page.
        button_names: The buttons to count (e.g. ``MeshcatTeleopSource.button_names``); each
            name's text before ":" is the key shown as the last one pressed.
    """

    def __init__(self, meshcat: Meshcat, button_names: Sequence[str]):
        self._meshcat = meshcat
        self._names = tuple(button_names)
        self._last_counts = self._Counts()
        self._total = 0
        self._last_key = ""

    def _Counts(self) -> tuple[int, ...]:
        counts = []
        for name in self._names:
            try:
                counts.append(self._meshcat.GetButtonClicks(name))
            except RuntimeError:  # The button was deleted: it counts nothing more.
                counts.append(0)
        return tuple(counts)

    def Text(self) -> str:
        """``keys received N (last: K)``, counting the presses since the last call too."""
        counts = self._Counts()
        for name, count, last in zip(self._names, counts, self._last_counts, strict=True):
            new = count - last if count >= last else count  # Re-added: counts from 0.
            if new > 0:
                self._total += new
                self._last_key = name.split(":")[0]
        self._last_counts = counts
        if self._total == 0:
            return "keys received 0 (click into the page, then press a key)"
        return f"keys received {self._total} (last: {self._last_key})"


def OperatorPrompt(source) -> str:
    """What the operator is to do, for the operator source in use (the board's first line)."""
    name = type(source).__name__
    if name == "MeshcatTeleopSource":
        return "Click into the page: W/S A/D R/F move the hand, G clutch, Space grasp"
    if name == "NetworkOperatorSource":
        return "Headset: hold the grip (clutch) and move the hand; A grasps"
    return f"Operator input: {name}"


def MakeOperatorStatus(diagram, meshcat: Meshcat | None, scenario: Scenario, source,
                       extra=None, stream=None):
    """The terminal status line (on ``stream``, default stderr), plus the board in the Meshcat
    scene when there is a page (with the key-press count for the keyboard source)."""
    if meshcat is None:
        return TeleopStatusLine(diagram, stream=stream, extra=extra)
    keys = (KeyPressCounter(meshcat, source.button_names).Text
            if hasattr(source, "button_names") else None)
    return TeleopStatusLine(diagram, stream=stream, extra=extra,
                            board=MeshcatStatusBoard(meshcat, scenario),
                            prompt=OperatorPrompt(source), keys=keys)
