"""`granular --help` and every subcommand's help are written for users: each option says what
it does and shows its default; no developer notes or issue numbers."""
import argparse
import re

from granular.cli import build_parser


def parsers(parser=None, name="granular"):
    parser = parser or build_parser()
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for command, child in action.choices.items():
                yield from parsers(child, f"{name} {command}")


def test_every_option_has_help_and_shows_its_default():
    for name, parser in parsers():
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            label = f"{name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help and len(action.help) > 5, f"{label} has no help"
            default = action.default
            if action.option_strings and default not in (None, [], "", argparse.SUPPRESS) \
                    and not isinstance(default, bool):
                shown = parser.formatter_class(name)._get_help_string(action) % vars(action)
                assert "default" in shown, f"{label}: default {default!r} not shown"


def test_help_texts_are_for_users():
    for name, parser in parsers():
        text = parser.format_help()
        assert not re.search(r"\bissue \d+", text, re.IGNORECASE), name
        assert "DESIGN.md" not in text, name
        assert "register(" not in text, name


def test_top_level_help_shows_how_to_start():
    text = build_parser().format_help()
    assert "granular run configs/brazil_nut_2d.yaml" in text
    for command in ("run", "resume", "sweep", "plot", "render", "bench", "compare"):
        assert re.search(rf"^\s+{command}\s+\S", text, re.MULTILINE), command
