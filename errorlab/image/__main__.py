"""``python -m errorlab.image``: ``errorlab characterise`` (the D_pixel characterisation
of the disc detector on synthetic images, and its speed), same arguments."""

import sys

from ..cli import entry

if __name__ == "__main__":
    entry(["characterise", *sys.argv[1:]])
