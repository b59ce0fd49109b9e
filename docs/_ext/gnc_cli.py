"""Sphinx extension: the ``gnc-sym`` command-line reference, from the argparse parser itself.

``.. gnc-sym-cli::`` renders :func:`gnc_sym.cli.build_parser`'s help and then one section per
subcommand with that subparser's ``format_help()`` (at 90 columns), so every subcommand appears,
the built-in ones and those plugged in through ``derivations/cli_*.py`` (``COMMANDS``), with
exactly the text ``gnc-sym CMD --help`` prints.
"""
from __future__ import annotations

import argparse
import os

from docutils import nodes
from sphinx.util.docutils import SphinxDirective

WIDTH = "90"


def subcommands(parser):
    """``{name: (help, subparser)}`` of an argparse parser's subcommands, in the parser's order."""
    out = {}
    for action in parser._actions:                       # argparse has no public accessor
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                out[name] = (helps.get(name) or "", sub)
    return out


def _help(parser):
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = WIDTH                         # HelpFormatter reads the terminal width
    try:
        return parser.format_help()
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


class GncSymCli(SphinxDirective):
    """The directive: no arguments, no content; emits docutils nodes (works in reST and MyST)."""

    has_content = False

    def _literal(self, text):
        node = nodes.literal_block(text, text)
        node["language"] = "none"
        return node

    def run(self):
        from gnc_sym.cli import build_parser

        parser = build_parser()
        out = [self._literal(_help(parser))]
        for name, (help_, sub) in subcommands(parser).items():
            title = f"gnc-sym {name}"
            section = nodes.section()
            section["ids"].append(nodes.make_id(title))
            section["names"].append(nodes.fully_normalize_name(title))
            section += nodes.title(title, title)
            if help_:
                section += nodes.paragraph(text=help_[0].upper() + help_[1:] + ".")
            section += self._literal(_help(sub))
            self.state.document.note_implicit_target(section, section)
            out.append(section)
        return out


def setup(app):
    app.add_directive("gnc-sym-cli", GncSymCli)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
