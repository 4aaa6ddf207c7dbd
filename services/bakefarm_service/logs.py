"""Structured logs: one JSON object a line on stderr, with job, bake, lease and worker ids."""

from __future__ import annotations

import json
import logging
import sys
import time

__all__ = ["setup_logging", "log", "JsonFormatter"]

log = logging.getLogger("bakefarm.farm")
_FIELDS = ("event", "job_id", "bake_id", "worker_id", "lease_id", "outcome", "status", "path", "method",
           "seconds", "detail", "zone", "tod", "product", "source", "priority", "jobs", "worker_name",
           "hostname", "version", "failures", "sha256", "released", "failed_jobs", "url", "error")


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        d = {"ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created)) + f".{int(record.msecs):03d}Z",
             "level": record.levelname.lower(), "logger": record.name, "msg": record.getMessage()}
        for k in _FIELDS:
            v = record.__dict__.get(k)
            if v is not None:
                d[k] = v
        if record.exc_info:
            d["exc"] = self.formatException(record.exc_info)
        return json.dumps(d, default=str)


def setup_logging(level: str = "INFO") -> None:
    root = logging.getLogger("bakefarm")
    if not any(isinstance(h.formatter, JsonFormatter) for h in root.handlers):
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(JsonFormatter())
        root.addHandler(h)
        root.propagate = False
    root.setLevel(level)
