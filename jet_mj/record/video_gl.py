"""The video's OpenGL side: probing the backend and rasterising scenes off-screen.

:func:`jet_mj.gl_backend.choose_gl_backend` runs before MuJoCo is imported
here (MuJoCo reads ``MUJOCO_GL`` once, at import).
"""

from __future__ import annotations

import os

from jet_mj.gl_backend import choose_gl_backend

choose_gl_backend()  # a renderer: before MuJoCo is imported (it reads MUJOCO_GL once)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from jet_mj.record.video_encoder import VideoError  # noqa: E402


def gl_strings() -> dict[str, str]:
    """GL_RENDERER, GL_VENDOR and GL_VERSION of the current context (PyOpenGL)."""
    try:
        from OpenGL import GL

        def get(name: int) -> str:
            value = GL.glGetString(name)
            return value.decode(errors="replace") if value else "unknown"

        return {"gl_renderer": get(GL.GL_RENDERER), "gl_vendor": get(GL.GL_VENDOR),
                "gl_version": get(GL.GL_VERSION)}
    except Exception as exc:  # PyOpenGL missing or no context: say so, don't fail
        return {"gl_renderer": f"unknown ({type(exc).__name__})", "gl_vendor": "unknown",
                "gl_version": "unknown"}


def probe_gl() -> dict[str, str]:
    """Create and close a tiny off-screen renderer; returns its GL strings.

    Raises
    ------
    VideoError
        If no OpenGL context can be made with the current ``MUJOCO_GL``.
    """
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
    try:
        renderer = mujoco.Renderer(model, 32, 32)
    except Exception as exc:
        raise VideoError(f"no off-screen OpenGL context (MUJOCO_GL="
                         f"{os.environ.get('MUJOCO_GL', '')!r}): "
                         f"{str(exc).strip().splitlines()[0] if str(exc) else type(exc).__name__}"
                         ) from None
    try:
        return {"mujoco_gl": os.environ.get("MUJOCO_GL", ""), **gl_strings()}
    finally:
        renderer.close()


def describe_gl(info: dict[str, str]) -> str:
    """One line: the GL renderer, whether it is a CPU rasteriser, and MUJOCO_GL."""
    renderer = info.get("gl_renderer", "unknown")
    kind = "software (CPU)" if is_software_renderer(renderer) else "hardware"
    return (f"OpenGL renderer {renderer!r}, {kind}, "
            f"MUJOCO_GL={info.get('mujoco_gl') or '(default)'}")


def is_software_renderer(gl_renderer: str) -> bool:
    """True for Mesa's CPU rasterisers (llvmpipe, softpipe) and SwiftShader."""
    name = gl_renderer.lower()
    return any(k in name for k in ("llvmpipe", "softpipe", "swiftshader", "swrast"))


class OffscreenView:
    """An off-screen OpenGL context and framebuffer that rasterises given scenes.

    The scenes are filled elsewhere (``mjv_updateScene`` needs no context), so
    one view can draw scenes built by another thread. Create, use and close it
    in one thread. The pixels are those of :class:`mujoco.Renderer`: the same
    calls, the same vertical flip.
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int) -> None:
        self._context = mujoco.GLContext(width, height)
        self._context.make_current()
        self._mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self.buffer = np.zeros((height, width, 3), dtype=np.uint8)

    def render(self, scene: mujoco.MjvScene) -> np.ndarray:
        """Rasterise ``scene``; returns :attr:`buffer` (H, W, 3) uint8, top row first."""
        self._context.make_current()
        mujoco.mjr_render(self._rect, scene, self._mjr)
        mujoco.mjr_readPixels(self.buffer, None, self._rect, self._mjr)
        self.buffer[:] = np.flipud(self.buffer)
        return self.buffer

    def close(self) -> None:
        self._context.make_current()
        self._mjr.free()
        self._context.free()


def fixed_camera(camera_id: int) -> mujoco.MjvCamera:
    """The model's camera ``camera_id``, as :meth:`mujoco.Renderer.update_scene` makes it."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
    cam.fixedcamid = camera_id
    return cam


__all__ = ["OffscreenView", "describe_gl", "fixed_camera", "gl_strings",
           "is_software_renderer", "probe_gl"]
