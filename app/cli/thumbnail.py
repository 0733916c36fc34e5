"""``panocomp thumbnail``: a glTF model's picture as a PNG, drawn by the compositing renderer (the
editor's assets panel runs it in worker processes)."""
from __future__ import annotations

from .common import positive_int


def cmd_thumbnail(args) -> int:
    from panocomp.app.pipeline.thumbnail import write_thumbnail

    out = write_thumbnail(args.model, args.out, args.size)
    if not args.quiet:
        print(f"wrote {out}")
    return 0


def register(sub) -> None:
    """Add ``thumbnail`` to the main parser's subcommands."""
    from panocomp.app.pipeline.thumbnail import THUMBNAIL_SIZE

    s = sub.add_parser("thumbnail", help="a glTF model's thumbnail (PNG), framed and studio-lit")
    s.add_argument("model", metavar="MODEL", help=".glb or .gltf file")
    s.add_argument("out", metavar="OUT.png")
    s.add_argument("--size", type=positive_int, default=THUMBNAIL_SIZE, metavar="N",
                   help=f"width and height in pixels (default {THUMBNAIL_SIZE})")
    s.add_argument("--quiet", action="store_true", help="print nothing on success")
    s.set_defaults(func=cmd_thumbnail)
