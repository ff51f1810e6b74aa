#!/usr/bin/env python3
"""Writes ground_albedo.png, the ground texture of the albedo evaluation scene.

A 96 x 96 8-bit grey PNG read with `encoding: linear` (albedo = value / 255):
an 8 x 8 grid of 12-pixel patches with albedos drawn from 0.30..0.80 (a fixed
seed, so the file is reproducible) and a painted stripe of albedo 0.90, 6
pixels wide, across the middle. Standard library only (zlib for the PNG).
Usage: python3 make_texture.py [OUT.png]
"""
import random
import struct
import sys
import zlib

SIZE, CELL, STRIPE_ROW, STRIPE_WIDTH = 96, 12, 45, 6


def texture():
    rng = random.Random(20261216)
    cells = [[0.30 + 0.50 * rng.random() for _ in range(SIZE // CELL)] for _ in range(SIZE // CELL)]
    rows = []
    for r in range(SIZE):
        row = []
        for c in range(SIZE):
            albedo = 0.90 if STRIPE_ROW <= r < STRIPE_ROW + STRIPE_WIDTH else cells[r // CELL][c // CELL]
            row.append(int(round(albedo * 255)))
        rows.append(row)
    return rows


def png(rows):
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    raw = b"".join(b"\x00" + bytes(row) for row in rows)
    header = struct.pack(">IIBBBBB", len(rows[0]), len(rows), 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


if __name__ == "__main__":
    out = sys.argv[1] if len(sys.argv) > 1 else "ground_albedo.png"
    with open(out, "wb") as f:
        f.write(png(texture()))
