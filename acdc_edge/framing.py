"""How a camera frame is fed to the model and the answer brought back to the frame.

Two steps, decided once per caller size (:meth:`Framing.plan`):

1. Pixel scale. The network's filters learnt the 848x480 mode's pixel scale (fx ~ 427
   px; the card's ``frame_height``, 480). The D435 modes share one vertical field of
   view (the 4:3 640x480 mode's is ~10% wider), so a frame of height H is resized by
   s = frame_height / H, aspect kept: 1280x720 x2/3 -> 853x480, 640x360 x4/3 -> 853x480,
   424x240 x2 -> 848x480; 848x480 and 640x480 are fed at their size. Heights within
   ``RESIZE_TOLERANCE`` (10%) of frame_height are not resized (a 10% scale change costs
   the network less than resampling costs the sensor's depth), nor is anything when the
   model states no ``frame_height`` and has no fixed size. IR is resized by area
   (shrinking) or bilinearly, sensor depth by the nearest sample (no depth is invented
   across an edge or a hole), landmark rows by their coordinates (none is lost), and the
   answer bilinearly back to H x W.
2. Model size, per axis: a caller (resized) size S and the model's T, T being the fixed
   input size, or for a symbolic graph S rounded UP to the size multiple, so the whole
   frame is completed:

   - S < T: the image is centred in the model's frame; IR is padded by edge replication,
     depth and sparse with 0 (no depth); the answer is cropped back to S.
   - S > T (a fixed graph smaller than the frame, e.g. 848 on an 832-wide model): the
     centre T pixels go to the model, (S - T) // 2 cut on the left/top and the rest on the
     right/bottom; the cut border is NOT predicted but filled with the nearest predicted
     column/row (edge replication), logged once as a warning. More than
     ``MAX_CUT_FRACTION`` (10%) cut from an axis is an error: the model does not take
     such frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

RESIZE_TOLERANCE = 0.1
MAX_CUT_FRACTION = 0.1


@dataclass(frozen=True)
class Axis:
    """How one axis of the (resized) caller image maps onto the model's: a common run of
    ``length`` pixels starting at ``caller`` in the caller's image, ``model`` in the
    model's."""

    size: int  # caller's (resized) size
    target: int  # model's size
    caller: int
    model: int
    length: int

    @classmethod
    def fit(cls, size: int, target: int) -> Axis:
        caller = max(0, (size - target) // 2)
        model = max(0, (target - size) // 2)
        return cls(size, target, caller, model, min(size, target))

    @property
    def identity(self) -> bool:
        return self.size == self.target

    @property
    def cut(self) -> int:
        """Caller pixels the model does not see."""
        return self.size - self.length

    def caller_slice(self) -> slice:
        return slice(self.caller, self.caller + self.length)

    def model_slice(self) -> slice:
        return slice(self.model, self.model + self.length)

    def model_pad(self) -> tuple[int, int]:
        return self.model, self.target - self.model - self.length

    def caller_border(self) -> tuple[int, int]:
        return self.caller, self.size - self.caller - self.length


@dataclass(frozen=True)
class Framing:
    """The plan for one caller size: resize (H, W) -> ``resized``, then the axes."""

    caller: tuple[int, int]  # (H, W) as given
    resized: tuple[int, int]  # (h, w) fed to the axes; == caller when not resized
    ya: Axis
    xa: Axis

    @classmethod
    def plan(
        cls,
        caller: tuple[int, int],
        model_size: tuple[int, int] | None,
        multiple: int,
        frame_height: int | None,
    ) -> Framing:
        """Raises ValueError when the model would cut more than ``MAX_CUT_FRACTION`` of
        an axis of the (resized) frame."""
        height, width = caller
        resized = caller
        if frame_height:
            s = frame_height / height
            if abs(s - 1.0) > RESIZE_TOLERANCE:
                resized = (int(frame_height), max(1, int(round(width * s))))
        if model_size is None:
            model_size = tuple(max(multiple, -(-n // multiple) * multiple) for n in resized)
        ya, xa = Axis.fit(resized[0], model_size[0]), Axis.fit(resized[1], model_size[1])
        plan = cls(caller, resized, ya, xa)
        for axis, name in ((ya, "height"), (xa, "width")):
            if axis.cut > MAX_CUT_FRACTION * axis.size:
                raise ValueError(
                    f"the model takes {model_size[1]}x{model_size[0]} frames; a "
                    f"{width}x{height} frame{plan._resized_note()} would lose "
                    f"{100 * axis.cut / axis.size:.0f}% of its {name}: use a model exported "
                    f"at that size or with dynamic H, W (acdc-export onnx --dynamic)"
                )
        return plan

    @property
    def scaled(self) -> bool:
        return self.resized != self.caller

    @property
    def model_size(self) -> tuple[int, int]:
        return self.ya.target, self.xa.target

    @property
    def identity(self) -> bool:
        return not self.scaled and self.ya.identity and self.xa.identity

    @property
    def cuts(self) -> bool:
        return bool(self.ya.cut or self.xa.cut)

    def _resized_note(self) -> str:
        return f" (resized to {self.resized[1]}x{self.resized[0]})" if self.scaled else ""

    def describe(self) -> str:
        h, w = self.caller
        th, tw = self.model_size
        return f"{w}x{h}{self._resized_note()} -> model {tw}x{th}"

    # -- caller -> model ------------------------------------------------------------

    def resize_ir(self, ir: np.ndarray) -> np.ndarray:
        if not self.scaled:
            return ir
        shrink = self.resized[0] < self.caller[0]
        return cv2.resize(ir, self.resized[::-1],
                          interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)

    def resize_depth(self, depth: np.ndarray) -> np.ndarray:
        if not self.scaled:
            return depth
        return cv2.resize(depth, self.resized[::-1], interpolation=cv2.INTER_NEAREST_EXACT)

    def resize_rows(self, rows: np.ndarray) -> np.ndarray:
        """(u, v, z) rows in the caller's pixels -> the resized image's (pixel centres
        at integers: u' = (u + 0.5) w / W - 0.5)."""
        if not self.scaled:
            return rows
        sy, sx = (r / c for r, c in zip(self.resized, self.caller, strict=True))
        out = np.array(rows, dtype=np.float64, copy=True)
        out[:, 0] = (out[:, 0] + 0.5) * sx - 0.5
        out[:, 1] = (out[:, 1] + 0.5) * sy - 0.5
        return out

    def to_model(
        self,
        image: np.ndarray,
        buffer: np.ndarray,
        *,
        replicate: bool = False,
        scale: float | None = None,
    ) -> np.ndarray:
        """The (resized) image as a (1, 1, Ht, Wt) float32 model input (times ``scale``
        if given), written into ``buffer`` (whose pad border is zero) unless the image can
        be passed as it is."""
        ya, xa = self.ya, self.xa
        if ya.identity and xa.identity and scale is None and image.dtype == np.float32:
            if image.flags.c_contiguous:
                return image.reshape(1, 1, *image.shape)  # no copy
        window = image[ya.caller_slice(), xa.caller_slice()]
        top, left = ya.model, xa.model
        h, w = window.shape
        dst = buffer[0, 0, top : top + h, left : left + w]
        if scale is None:
            np.copyto(dst, window, casting="unsafe")
        else:
            np.multiply(window, np.float32(scale), out=dst, casting="unsafe")
        if replicate:  # the pad border repeats the nearest edge pixel (in place: no copy)
            plane = buffer[0, 0]
            plane[top : top + h, :left] = plane[top : top + h, left : left + 1]
            plane[top : top + h, left + w :] = plane[top : top + h, left + w - 1 : left + w]
            plane[:top] = plane[top]
            plane[top + h :] = plane[top + h - 1]
        return buffer

    def rasterise_rows(
        self, rows: np.ndarray, buffer: np.ndarray, previous: np.ndarray | None
    ) -> tuple[tuple[int, int, int, int], np.ndarray]:
        """Landmark rows (u, v, z) of the caller's frame into the model input ``buffer``
        (1, 1, Ht, Wt), in place: the rule of ``acdc_edge.landmarks.rasterise_landmarks``
        (nearest pixel floor(x + 0.5), the nearest landmark wins a shared pixel; z <= 0 or
        non-finite values are invalid) on the (resized) frame, then only the pixels the
        model sees are written. ``previous``: the flat indices written last time into
        this buffer (zeroed first; None: the whole buffer is zeroed). Returns the counts
        (written, outside, invalid, occluded) on the (resized) frame and the flat indices
        written now. No HxW array is allocated or copied."""
        plane = buffer[0, 0]
        if previous is None:
            plane[:] = 0.0
        else:
            plane.flat[previous] = 0.0
        r = np.asarray(self.resize_rows(rows), dtype=np.float64)
        u, v, z = r[:, 0], r[:, 1], r[:, 2]
        with np.errstate(invalid="ignore", over="ignore"):
            z32 = z.astype(np.float32)
            valid = np.isfinite(u) & np.isfinite(v) & np.isfinite(z) & (z > 0) & (z32 > 0)
            cf, rf = np.floor(u[valid] + 0.5), np.floor(v[valid] + 0.5)
        h, w = self.resized
        inside = (cf >= 0) & (rf >= 0) & (cf < w) & (rf < h)
        cols, rws, zs = cf[inside].astype(np.int64), rf[inside].astype(np.int64), z32[valid][inside]
        cell = rws * w + cols
        order = np.lexsort((zs, cell))  # by pixel, nearest first
        cell, zs = cell[order], zs[order]
        first = np.empty(len(cell), bool)
        first[:1] = True
        np.not_equal(cell[1:], cell[:-1], out=first[1:])
        cell, zs = cell[first], zs[first]
        rws, cols = cell // w, cell % w
        n_valid, n_inside = int(valid.sum()), int(inside.sum())
        counts = (len(cell), n_valid - n_inside, len(r) - n_valid, n_inside - len(cell))
        # caller (resized) pixel -> model pixel, only inside the window the model sees
        my, mx = rws - self.ya.caller + self.ya.model, cols - self.xa.caller + self.xa.model
        seen = ((rws >= self.ya.caller) & (rws < self.ya.caller + self.ya.length)
                & (cols >= self.xa.caller) & (cols < self.xa.caller + self.xa.length))
        index = my[seen] * self.xa.target + mx[seen]
        plane.flat[index] = zs[seen]
        return counts, index

    # -- model -> caller ------------------------------------------------------------

    def to_caller(self, pred: np.ndarray) -> np.ndarray:
        """The model's Ht x Wt prediction at the caller's H x W."""
        ya, xa = self.ya, self.xa
        if ya.identity and xa.identity:
            out = pred  # the session's fresh output: no copy needed
        else:
            out = pred[ya.model_slice(), xa.model_slice()]
            (top, bottom), (left, right) = ya.caller_border(), xa.caller_border()
            if top or bottom or left or right:
                out = cv2.copyMakeBorder(out, top, bottom, left, right, cv2.BORDER_REPLICATE)
            elif not self.scaled:
                out = out.copy()  # not a view into the session's output
        if self.scaled:
            return cv2.resize(out, self.caller[::-1], interpolation=cv2.INTER_LINEAR)
        return np.ascontiguousarray(out, dtype=np.float32)
