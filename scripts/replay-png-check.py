#!/usr/bin/env python3
"""Checks that a screenshot of a replay shows a drawn scene, not a blank canvas.

Usage: replay-png-check.py SHOT.png [LEFT TOP RIGHT BOTTOM]

The box (fractions of the image, default: the 3D view of the page's layout) must hold many
distinct colours and a share of bright pixels (the robot's rods and arms, the trails and the
markers are light on the dark background; the floor grid is dark). Prints the figures and
exits 1 when the box looks blank. Standard library only: a small PNG decoder (8-bit RGB or
RGBA, non-interlaced, the five filter types).
"""

import struct
import sys
import zlib


def read_png(path):
    with open(path, "rb") as f:
        data = f.read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path}: not a PNG file")
    pos = 8
    idat = []
    width = height = None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            width, height, depth, ctype, _, _, interlace = struct.unpack(">IIBBBBB", body)
            if depth != 8 or ctype not in (2, 6) or interlace != 0:
                raise ValueError(f"{path}: unsupported PNG (depth {depth}, colour type {ctype}, interlace {interlace})")
            channels = 3 if ctype == 2 else 4
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    raw = zlib.decompress(b"".join(idat))
    stride = width * channels
    rows = []
    prev = bytearray(stride)
    i = 0
    for _ in range(height):
        ftype = raw[i]
        line = bytearray(raw[i + 1 : i + 1 + stride])
        i += 1 + stride
        for x in range(stride):
            a = line[x - channels] if x >= channels else 0
            b = prev[x]
            c = prev[x - channels] if x >= channels else 0
            if ftype == 1:
                line[x] = (line[x] + a) & 255
            elif ftype == 2:
                line[x] = (line[x] + b) & 255
            elif ftype == 3:
                line[x] = (line[x] + ((a + b) >> 1)) & 255
            elif ftype == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                line[x] = (line[x] + pred) & 255
            elif ftype != 0:
                raise ValueError(f"{path}: bad filter type {ftype}")
        rows.append(bytes(line))
        prev = line
    return width, height, channels, rows


def main():
    if len(sys.argv) not in (2, 6):
        print(__doc__.strip().splitlines()[2], file=sys.stderr)
        return 2
    path = sys.argv[1]
    box = [float(v) for v in sys.argv[2:6]] if len(sys.argv) == 6 else [0.0, 0.10, 0.78, 0.62]
    w, h, ch, rows = read_png(path)
    x0, y0, x1, y1 = int(box[0] * w), int(box[1] * h), int(box[2] * w), int(box[3] * h)
    colours = set()
    bright = 0
    total = 0
    for y in range(y0, y1):
        row = rows[y]
        for x in range(x0, x1):
            r, g, b = row[ch * x], row[ch * x + 1], row[ch * x + 2]
            colours.add((r, g, b))
            total += 1
            if 0.299 * r + 0.587 * g + 0.114 * b > 110:
                bright += 1
    share = bright / max(1, total)
    ok = len(colours) >= 300 and share >= 0.005
    print(f"{path}: {w}x{h}, view box {x1 - x0}x{y1 - y0}: {len(colours)} distinct colours, "
          f"{100 * share:.2f} % bright pixels -> {'drawn' if ok else 'BLANK'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
