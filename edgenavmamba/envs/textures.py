"""A fast texture loader for MiniWorld.

MiniWorld loads each texture through pyglet, whose pixel-format conversion (a regex over every
pixel) takes over a second per texture file; with domain randomization a worker meets some 30
files. This loader decodes with OpenCV and uploads the same RGBA bytes, bottom row first as
pyglet hands them to OpenGL, so the rendered images are the same.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from miniworld.opengl import Texture
from pyglet.gl import (
    GL_GENERATE_MIPMAP_HINT,
    GL_LINEAR,
    GL_LINEAR_MIPMAP_LINEAR,
    GL_NICEST,
    GL_RGB,
    GL_RGBA,
    GL_TEXTURE_2D,
    GL_TEXTURE_MAG_FILTER,
    GL_TEXTURE_MIN_FILTER,
    GL_UNSIGNED_BYTE,
    GLuint,
    glBindTexture,
    glEnable,
    glGenerateMipmap,
    glGenTextures,
    glHint,
    glTexImage2D,
    glTexParameteri,
)


@dataclass
class GLTexture:
    """What MiniWorld's Texture needs of a pyglet texture."""

    id: int
    width: int
    height: int
    target: int = GL_TEXTURE_2D


def load_texture(tex_path: str) -> GLTexture:
    image = cv2.imread(tex_path, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FileNotFoundError(f"cannot read texture {tex_path}")
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGRA)
    elif image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2BGRA)
    rgba = np.ascontiguousarray(cv2.cvtColor(image, cv2.COLOR_BGRA2RGBA)[::-1])
    height, width = rgba.shape[:2]
    tex_id = GLuint(0)
    glGenTextures(1, tex_id)
    glEnable(GL_TEXTURE_2D)
    glBindTexture(GL_TEXTURE_2D, tex_id)
    glTexImage2D(GL_TEXTURE_2D, 0, GL_RGB, width, height, 0, GL_RGBA, GL_UNSIGNED_BYTE, rgba.tobytes())
    glHint(GL_GENERATE_MIPMAP_HINT, GL_NICEST)
    glGenerateMipmap(GL_TEXTURE_2D)
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_LINEAR)
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_LINEAR_MIPMAP_LINEAR)
    glBindTexture(GL_TEXTURE_2D, 0)
    return GLTexture(tex_id.value, width, height)


def install_fast_texture_loader() -> None:
    Texture.load = classmethod(lambda cls, tex_path: load_texture(tex_path))
