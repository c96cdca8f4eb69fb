"""Detection data: YOLO-format folders, the MiniWorld Shapes generator and the data module.

The data module needs Lightning; import it from :mod:`edgenavmamba.data.datamodule` (it is also
re-exported here lazily as ``YoloDataModule``).
"""

from __future__ import annotations

from typing import Any

__all__ = ["YoloDataModule"]


def __getattr__(name: str) -> Any:
    if name == "YoloDataModule":
        from edgenavmamba.data.datamodule import YoloDataModule

        return YoloDataModule
    raise AttributeError(name)
