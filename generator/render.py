"""Render the engine decks from templates/<engine>/<stage>.in.j2 (Jinja2). Engine syntax lives in the templates."""
from __future__ import annotations

from pathlib import Path

import jinja2

TEMPLATES = Path(__file__).resolve().parent.parent / "templates"


def environment(engine: str) -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader([str(TEMPLATES / engine), str(TEMPLATES)]),
        undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True,
    )
    env.filters["g"] = lambda v: f"{float(v):.10g}"
    return env


def render(engine: str, template: str, context: dict) -> str:
    return environment(engine).get_template(template).render(**context)


def render_to(path: Path, engine: str, template: str, context: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(engine, template, context))
    return path
