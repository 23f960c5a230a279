"""Quality report of a reconstructed frame: report.json and a self-contained report.html."""
from .build import ReportOptions, build_report

__all__ = ["ReportOptions", "build_report"]
