#!/usr/bin/env python3
"""Lay out an ImageNet evaluation set the way `a2uav-edge analyze --dataset`
reads it: one flat folder of `nXXXXXXXX_<name>.JPEG` files, the WordNet id
first (as in the shared 800-image sample).

Two sources are understood; nothing is copied, the output holds symlinks:

  ImageNetV2 (10 images per class, held out from every model's training):
    deploy/imagenet-flat.py v2 imagenetv2-matched-frequency-format-val OUT
  Its folders are named by class index 0..999; the index -> WordNet id map
  is `imagenet-classes.tsv` (`--classes`, default ../shared/datasets/).

  ImageNet-1k validation (50 images per class), with the label file of the
  Kaggle release (`LOC_val_solution.csv`: `ImageId,PredictionString`, the
  first word of which is the WordNet id):
    deploy/imagenet-flat.py val ILSVRC/Data/CLS-LOC/val OUT --solution LOC_val_solution.csv

Errors name the file and what was expected; nothing is written for an input
that fails, and an existing OUT must be empty.
"""

import argparse
import csv
import os
import re
import sys
from pathlib import Path

WNID = re.compile(r"^n\d{8}$")
IMAGE = re.compile(r"\.(jpe?g|png)$", re.IGNORECASE)


def fail(msg):
    sys.exit(f"imagenet-flat: {msg}")


def read_classes(path):
    index = {}
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f, delimiter="\t"))
    except OSError as e:
        fail(f"{path}: {e.strerror}")
    if not rows or rows[0][:2] != ["index", "wnid"]:
        fail(f"{path}: expected a header `index<TAB>wnid<TAB>name`")
    for n, row in enumerate(rows[1:], start=2):
        if len(row) < 2 or not row[0].isdigit() or not WNID.match(row[1]):
            fail(f"{path}:{n}: expected `<index> <wnid> <name>`, got {row!r}")
        index[int(row[0])] = row[1]
    return index


def v2_links(src, classes):
    index = read_classes(classes)
    links = []
    for d in sorted(src.iterdir()):
        if not d.is_dir():
            continue
        if not d.name.isdigit() or int(d.name) not in index:
            fail(f"{d}: expected a class-index folder 0..{max(index)}")
        wnid = index[int(d.name)]
        for f in sorted(d.iterdir()):
            if IMAGE.search(f.name):
                links.append((f, f"{wnid}_v2_{d.name}_{f.stem}.JPEG"))
    return links


def val_links(src, solution):
    links = []
    try:
        with open(solution, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        fail(f"{solution}: {e.strerror}")
    if not rows or rows[0][:2] != ["ImageId", "PredictionString"]:
        fail(f"{solution}: expected a header `ImageId,PredictionString`")
    for n, row in enumerate(rows[1:], start=2):
        wnid = row[1].split()[0] if len(row) >= 2 and row[1].split() else ""
        if not WNID.match(wnid):
            fail(f"{solution}:{n}: expected a WordNet id first in PredictionString, got {row!r}")
        f = src / f"{row[0]}.JPEG"
        if not f.is_file():
            fail(f"{solution}:{n}: {f} does not exist")
        links.append((f, f"{wnid}_{row[0]}.JPEG"))
    return links


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("kind", choices=["v2", "val"])
    p.add_argument("src", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--classes", type=Path,
                   default=Path(__file__).resolve().parent / "../../shared/datasets/imagenet-classes.tsv")
    p.add_argument("--solution", type=Path, help="LOC_val_solution.csv (kind val)")
    a = p.parse_args()
    if not a.src.is_dir():
        fail(f"{a.src}: not a folder")
    if a.kind == "val" and a.solution is None:
        fail("val: --solution LOC_val_solution.csv is required")
    links = v2_links(a.src, a.classes) if a.kind == "v2" else val_links(a.src, a.solution)
    if not links:
        fail(f"{a.src}: no images found")
    if a.out.exists() and any(a.out.iterdir()):
        fail(f"{a.out}: exists and is not empty")
    a.out.mkdir(parents=True, exist_ok=True)
    for target, name in links:
        os.symlink(target.resolve(), a.out / name)
    per_class = {}
    for _, name in links:
        per_class[name[:9]] = per_class.get(name[:9], 0) + 1
    print(f"{len(links)} images of {len(per_class)} classes in {a.out} "
          f"({min(per_class.values())}-{max(per_class.values())} per class)")


if __name__ == "__main__":
    main()
