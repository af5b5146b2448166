"""One option convention for the scripts, colmap_boost's: a path option ends in _path.

add_renamed(parser, "--colmap_boost_path", "--colmap_boost", dest="colmap_boost", ...) declares
the new spelling and keeps 0.1.0's working in 0.2 with a note on stderr (hidden from --help; it
goes in 0.3). Python 3 standard library only; the scripts in benchmarks/ and eth_sfm_scripts/
import it from here.
"""

import argparse
import sys


def add_renamed(parser, name, old_name, **options):
    """--NAME with `options`, and OLD_NAME writing the same destination, with a note. The two
    exclude each other; `required=True` asks for one of them."""
    spellings = parser.add_mutually_exclusive_group(required=options.pop("required", False))
    spellings.add_argument(name, **options)

    class OldSpelling(argparse.Action):
        def __call__(self, parser, namespace, values, option_string=None):
            print(f"note: {old_name} is deprecated (it goes in 0.3); use {name}", file=sys.stderr)
            setattr(namespace, self.dest, values)

    kept = {k: v for k, v in options.items() if k in ("dest", "type", "nargs", "metavar")}
    kept.setdefault("dest", name.lstrip("-"))
    spellings.add_argument(old_name, action=OldSpelling, help=argparse.SUPPRESS, **kept)
