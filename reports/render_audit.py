"""Render an AuditDocument as one self-contained html file or as markdown (+ frame PNGs)."""

from __future__ import annotations

import base64
import json
from pathlib import Path

from sufia.errors import UsageError
from sufia.reports.audit import AuditDocument
from sufia.reports.failure import rule_text
from sufia.reports.render_html import stylesheet, template_environment


def _context(doc: AuditDocument) -> dict:
    return {
        "doc": doc,
        "scenario": json.dumps(doc.header.scenario, indent=2, sort_keys=True, default=str),
        "checker": json.dumps(doc.outcome.checker if doc.outcome else {}, indent=2, sort_keys=True, default=str),
        "integrity": json.dumps(doc.integrity, indent=2, sort_keys=True, default=str),
        "integrity_ok": doc.integrity.get("ok"),
        "rule": rule_text().strip(),
        "key_frame_indices": {frame.frame_index for frame in doc.key_frames},
    }


def render_audit_html(doc: AuditDocument) -> str:
    return template_environment().get_template("audit.html.j2").render(css=stylesheet(), **_context(doc))


def render_audit_markdown(doc: AuditDocument, frame_dir: str) -> tuple[str, dict[str, bytes]]:
    """Markdown text and the PNG files (relative path -> bytes) its key frames link to."""
    env = template_environment()
    env.autoescape = False
    env.filters["mdcell"] = lambda text: str(text).replace("|", "\\|").replace("\n", "<br>")
    files, paths = {}, {}
    for frame in doc.key_frames:
        relative = f"{frame_dir}/frame_{frame.frame_index:05d}.png"
        files[relative] = base64.b64decode(frame.uri.split(",", 1)[1])
        paths[frame.frame_index] = relative
    text = env.get_template("audit.md.j2").render(frame_paths=paths, **_context(doc))
    return text, files


def write_audit(doc: AuditDocument, out: Path) -> list[Path]:
    """Write the audit to ``out`` (.html or .md); returns every file written."""
    suffix = out.suffix.lower()
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix in (".html", ".htm"):
        out.write_text(render_audit_html(doc), encoding="utf-8")
        return [out]
    if suffix == ".md":
        text, files = render_audit_markdown(doc, f"{out.stem}_frames")
        written = [out]
        for relative, data in files.items():
            path = out.parent / relative
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
            written.append(path)
        out.write_text(text, encoding="utf-8")
        return written
    raise UsageError(f"audit output {out} must end in .html or .md")
