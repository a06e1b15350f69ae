"""RgbaToRgb: drops the alpha channel of a rendered colour image."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgb8U, ImageRgba8U


class RgbaToRgb(LeafSystem):
    """Converts Drake's RGBA camera image to the RGB image MMIPN and users expect.

    Rendering happens only when the output is evaluated (Drake caches the result per context),
    so a diagram that never asks for the image never renders it.

    Ports:
        input ``rgba_image`` (ImageRgba8U), output ``rgb_image`` (ImageRgb8U), same size.
    """

    def __init__(self, width: int, height: int):
        super().__init__()
        self._width, self._height = width, height
        self.DeclareAbstractInputPort("rgba_image", AbstractValue.Make(ImageRgba8U(width, height)))
        self.DeclareAbstractOutputPort(
            "rgb_image", lambda: AbstractValue.Make(ImageRgb8U(width, height)), self._Calc)

    def _Calc(self, context, output) -> None:
        rgba = self.get_input_port(0).Eval(context)
        rgb = output.get_mutable_value()
        rgb.mutable_data[:] = rgba.data[:, :, :3]
