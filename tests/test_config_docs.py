"""docs/config.md is generated from the schema and current; it covers every key."""

from __future__ import annotations

import re
import typing

from pydantic import BaseModel

from genmos import config as C
from genmos.cli import main
from genmos.config_docs import DEFAULT_OUT, render


def test_committed_config_md_is_current():
    assert DEFAULT_OUT.read_text() == render(), "docs/config.md is out of date: run `genmos config-docs`"
    assert main(["config-docs", "--check"]) == 0


def test_check_fails_on_a_stale_file(tmp_path, capsys):
    stale = tmp_path / "config.md"
    stale.write_text(render().replace("horizontal field of view", "field of view"))
    assert main(["config-docs", "--check", "--out", str(stale)]) == 1
    assert "out of date" in capsys.readouterr().err
    assert main(["config-docs", "--out", str(stale)]) == 0 and stale.read_text() == render()


def _models(ann):
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        yield ann
        return
    for a in typing.get_args(ann):
        yield from _models(a)


def test_every_key_has_a_row_with_type_default_range_and_description():
    text = render()
    rows = {line.split("|")[1].strip().strip("`"): line for line in text.splitlines() if line.startswith("| `")}
    seen = set()

    def walk(model):
        if model in seen:
            return
        seen.add(model)
        for name, field in model.model_fields.items():
            assert any(k.rsplit(".", 1)[-1] == name for k in rows), f"{model.__name__}.{name} missing"
            assert field.description, f"{model.__name__}.{name} has no description"
            for sub in _models(field.annotation):
                walk(sub)

    walk(C.AgentConfig)
    for row in rows.values():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", row)[1:-1]]
        assert len(cells) == 5 and all(cells), row
    assert "`detectors.<id>.fov_deg` | number | `60.0` | > 0; < 180 | horizontal field of view" in text
    assert "**horizontal**" in text
