"""``python -m vla0_data.models.tiny OUT [--family qwen2_5_vl|qwen3_vl]``: a tiny model of a family,
built from a config (nothing downloaded), with the bundled Qwen tokenizer, saved to OUT. For
trying the whole loop (convert, train, predict, validate) on a laptop in a minute."""

from __future__ import annotations

import argparse
import sys

from vla0_data.models.families import FAMILIES


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m vla0_data.models.tiny", description=__doc__)
    parser.add_argument("out", help="folder to save the model and tokenizer in")
    parser.add_argument("--family", choices=sorted(FAMILIES), default="qwen2_5_vl")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    from vla0_data.errors import Vla0Error
    from vla0_data.models.qwen import load_tokenizer

    family = FAMILIES[args.family]
    try:
        family.tiny_model(seed=args.seed).save_pretrained(args.out)
        load_tokenizer(family=family).save_pretrained(args.out)
    except (OSError, Vla0Error) as e:  # an unwritable folder, a missing tokenizer package: one line
        where = getattr(e, "filename", None) or args.out
        print(f"vla0-data: error: {where}: {getattr(e, 'strerror', None) or e}", file=sys.stderr)
        sys.exit(2)
    print(f"wrote {args.out} (a tiny {family.name})")


if __name__ == "__main__":
    main()
