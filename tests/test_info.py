"""``edgenav info`` profiles every variant without building the fused scan kernel."""

import torch.utils.cpp_extension

from edgenavmamba.cli import main
from edgenavmamba.models import fused_scan, list_detectors


def test_info_builds_no_kernel(monkeypatch, capsys) -> None:
    def build(*args, **kwargs):
        raise AssertionError("edgenav info built the fused scan kernel")

    monkeypatch.setattr(fused_scan, "load_kernel", build)
    monkeypatch.setattr(torch.utils.cpp_extension, "load", build)
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in list_detectors())
