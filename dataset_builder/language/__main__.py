"""Command line of the language module.

    python -m dataset_builder.language parse "The left robot took the red mug from the front of the table."
    python -m dataset_builder.language parse "A jar lid was turned" --task twist
    python -m dataset_builder.language generate --task pour --seed 3
    python -m dataset_builder.language generate --tags '{"task": "twist", "action": "twist", ...}' --seed 0
    python -m dataset_builder.language vocab

Every command prints JSON on stdout. Invalid arguments (an unknown task, bad tags) exit with code 2.
"""

from __future__ import annotations

import argparse
import json
import random
import sys

from .inverse import parse
from .schema import Task
from .tagsets import sample_tags
from .templates import generate, vocabulary

TASKS = [t.value for t in Task]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m dataset_builder.language", description=__doc__.splitlines()[0]
    )
    commands = parser.add_subparsers(dest="command", required=True)

    p = commands.add_parser("parse", help="print the tags of a sentence")
    p.add_argument("sentence")
    p.add_argument(
        "--task", choices=TASKS, default=None, help="task whose tags to report (default: inferred)"
    )

    g = commands.add_parser("generate", help="print a tag set with its canonical sentence and paraphrases")
    source = g.add_mutually_exclusive_group(required=True)
    source.add_argument("--task", choices=TASKS, help="sample a random tag set of this task (seeded)")
    source.add_argument("--tags", help="the tag set as a JSON object")
    g.add_argument("--seed", type=int, default=0, help="seed of the tag draw and of the paraphrases")

    commands.add_parser("vocab", help="print the vocabulary size and words")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Runs the command line; returns the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command == "parse":
        out = parse(args.sentence, args.task)
    elif args.command == "generate":
        if args.tags is not None:
            try:
                tags = json.loads(args.tags)
                captions = generate(tags, args.seed)
            except (ValueError, TypeError) as err:  # json.JSONDecodeError is a ValueError
                parser.error(f"bad --tags: {err}")
        else:
            tags = sample_tags(args.task, random.Random(args.seed))
            captions = generate(tags, args.seed)
        out = {"tags": tags, "canonical": captions.canonical, "paraphrases": captions.paraphrases}
    else:
        words = sorted(vocabulary())
        out = {"size": len(words), "words": words}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
