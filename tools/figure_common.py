"""What qshape's figure scripts share: argument types, the --out check, and
saving with the description in the file's metadata."""

import argparse
import os

EXTENSIONS = (".png", ".pdf", ".svg")


def parse_size(text):
    try:
        w, h = (float(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH in inches (e.g. 8x5), got {text!r}")
    if not (w > 0 and h > 0):
        raise argparse.ArgumentTypeError(f"the size must be positive, got {text!r}")
    return w, h


def positive_int(text):
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text}")
    return value


def text_attr(attrs, key, default=""):
    value = attrs.get(key, default)
    return value.decode() if isinstance(value, bytes) else str(value)


def check_out(parser, out):
    """Refuses (parser.error) an --out whose format or directory will not do."""
    if os.path.splitext(out)[1].lower() not in EXTENSIONS:
        parser.error(f"--out {out}: the extension must be one of {', '.join(EXTENSIONS)}")
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        parser.error(f"--out {out}: no directory {folder}")


def save(fig, out, dpi, title, description, creator):
    """Writes the figure by its extension, title and description in the metadata."""
    if os.path.splitext(out)[1].lower() == ".pdf":
        metadata = {"Title": title, "Subject": description, "Creator": creator}
    else:
        metadata = {"Title": title, "Description": description}
    fig.savefig(out, dpi=dpi, metadata=metadata)
