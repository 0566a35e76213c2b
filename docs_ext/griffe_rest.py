"""Griffe extension for the API reference (mkdocs.yml, mkdocstrings python handler).

stsopt's docstrings are Google style with a few reStructuredText habits that
Markdown renders badly. Before mkdocstrings parses a docstring, this rewrites
them, outside inline code:

- roles such as ``:class:`~stsopt.nlp.builder.ManifoldNLP``` or
  ``:func:`load_exported``` become inline code (```ManifoldNLP```,
  ```load_exported```; ``~`` keeps the last component, as in Sphinx);
- a paragraph ending in ``::`` before an indented literal block ends in ``:``
  (the block is a Markdown code block as it stands);
- an entry that documents several names at once in an ``Attributes:`` or
  ``Args:`` section (``lbx, ubx, lbg, ubg, x0: numeric bounds ...``, the form
  ``stsopt.problem.settings_reference`` also reads) becomes one entry per name
  with the same description (Griffe would take ``ubx, ...`` for a type);
- two bracketed groups separated by a space, as in ``band [lo, hi] [m]``
  (units after a bracketed range), which Markdown reads as the reference
  link ``[text][id]`` (mkdocs-autorefs then warns that it cannot find the
  target ``m`` and ``mkdocs build --strict`` aborts): the second bracket is
  escaped so the text renders as written. Each such docstring is logged at
  INFO level with its file and line, so that it can be reworded at the source.

Docstrings without these are left as they are. Intentional cross-references
(``[Manifold][stsopt.manifold.Manifold]``, no space between the brackets) are
not touched.
"""

from __future__ import annotations

import logging
import re
from typing import Any

import griffe

_LOG = logging.getLogger("mkdocs.docs_ext.griffe_rest")
_CODE = re.compile(r"``.+?``|`[^`\n]+`", re.S)
_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|exc|obj|const):`(?P<tilde>~?)(?P<target>[^`]+)`")
_PAIR = re.compile(r"(\][ \t]+)\[")
_LITERAL = re.compile(r"(\S)::[ \t]*\n(?=[ \t]*\n[ \t]+\S)")
_SECTION = re.compile(r"^(?P<title>[A-Z][A-Za-z ]*):\s*$")
_NAMED_SECTIONS = {"Args", "Arguments", "Attributes", "Parameters", "Params", "Other Parameters",
                   "Keyword Args", "Keyword Arguments"}
_SEVERAL = re.compile(r"^(?P<indent>[ \t]+)(?P<names>\w+(?:,[ \t]*\w+)+):(?P<rest>[ \t].*)?$")


def _role(match: re.Match) -> str:
    target = match.group("target")
    return f"`{target.rsplit('.', 1)[-1] if match.group('tilde') else target}`"


def _one_entry_per_name(text: str) -> str:
    lines, out, section, i = text.split("\n"), [], None, 0
    while i < len(lines):
        line = lines[i]
        heading = _SECTION.match(line)
        if heading:
            section = heading.group("title")
        elif line and not line[0].isspace():
            section = None
        several = _SEVERAL.match(line) if section in _NAMED_SECTIONS else None
        if not several:
            out.append(line)
            i += 1
            continue
        indent = several.group("indent")
        body = [several.group("rest") or ""]
        i += 1
        while i < len(lines) and lines[i].strip() and len(lines[i]) - len(lines[i].lstrip()) > len(indent):
            body.append("\n" + lines[i])
            i += 1
        for name in several.group("names").split(","):
            out.append(f"{indent}{name.strip()}:" + "".join(body))
    return "\n".join(out)


def rewrite(text: str) -> tuple[str, int]:
    """``text`` with the rewrites above; also the number of escaped ``] [`` pairs."""
    text = _one_entry_per_name(_LITERAL.sub(r"\1:\n", _ROLE.sub(_role, text)))
    out, escaped, last = [], 0, 0
    for code in _CODE.finditer(text):
        plain, n = _PAIR.subn(r"\1\\[", text[last:code.start()])
        out += [plain, code.group(0)]
        escaped += n
        last = code.end()
    plain, n = _PAIR.subn(r"\1\\[", text[last:])
    out.append(plain)
    return "".join(out), escaped + n


class RestToMarkdown(griffe.Extension):
    """Rewrite the reStructuredText habits of stsopt's docstrings into Markdown."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        docstring = obj.docstring
        if docstring is None:
            return
        text, escaped = rewrite(docstring.value)
        if escaped:
            where = f"{obj.relative_filepath}:{docstring.lineno}" if docstring.lineno else obj.path
            _LOG.info("docs_ext.griffe_rest: escaped %d '[..] [..]' pair(s) in the docstring of %s (%s); "
                      "Markdown would read them as a reference link", escaped, obj.path, where)
        docstring.value = text
