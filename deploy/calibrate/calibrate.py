#!/usr/bin/env python3
"""Stereo calibration for navcam's two LifeCams (desktop tool; needs OpenCV's Python bindings).

Detects a chessboard in every left/right pair, calibrates each camera, then the pair
(cv2.stereoCalibrate), rectifies (cv2.stereoRectify, alpha = -1: OpenCV's default scaling) and
writes an OpenCV FileStorage YAML with M1 D1 M2 D2 R T E F R1 R2 P1 P2 Q plus image_width,
image_height, square_size and units, which `navcam` loads (src/calib/). Prints the RMS
reprojection errors.

Examples:
    calibrate.py --left 'cap/left*.png' --right 'cap/right*.png' --board 9x6 --square 0.025 \
        --out calib.yml
    calibrate.py --list stereo_calib.xml --board 9x6 --out calib.yml    # OpenCV's sample list

Pairs are matched by sorted file name; pairs where either image lacks the board are skipped
(and reported). `--square` is the side of one chessboard square in metres: T (and so the
baseline navcam derives) comes out in the same unit.
"""
import argparse
import glob
import os
import sys

import cv2
import numpy as np


def parse_board(text):
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"board must be COLSxROWS inner corners, got {text!r}")
    if cols < 2 or rows < 2:
        raise argparse.ArgumentTypeError("board needs at least 2x2 inner corners")
    return cols, rows


def read_list(path):
    """Image pairs from an OpenCV image-list file (<imagelist> of alternating left, right)."""
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        sys.exit(f"cannot open image list {path}")
    node = fs.getNode("imagelist")
    names = [node.at(i).string() for i in range(node.size())]
    fs.release()
    if len(names) % 2:
        sys.exit(f"{path}: odd number of images in imagelist")
    base = os.path.dirname(os.path.abspath(path))
    names = [n if os.path.isabs(n) else os.path.join(base, n) for n in names]
    return list(zip(names[0::2], names[1::2]))


def find_corners(gray, board):
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, corners = cv2.findChessboardCorners(gray, board, flags=flags)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)
    return cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), crit)


def detect(pairs, board):
    """Returns (kept pairs, left corners, right corners, image size)."""
    kept, pts_l, pts_r, size = [], [], [], None
    for lp, rp in pairs:
        left = cv2.imread(lp, cv2.IMREAD_GRAYSCALE)
        right = cv2.imread(rp, cv2.IMREAD_GRAYSCALE)
        if left is None or right is None:
            print(f"skip {lp} / {rp}: cannot read", file=sys.stderr)
            continue
        if left.shape != right.shape or (size is not None and size != left.shape[::-1]):
            print(f"skip {lp} / {rp}: image sizes differ", file=sys.stderr)
            continue
        size = left.shape[::-1]
        cl, cr = find_corners(left, board), find_corners(right, board)
        if cl is None or cr is None:
            print(f"skip {lp} / {rp}: chessboard not found", file=sys.stderr)
            continue
        kept.append((lp, rp))
        pts_l.append(cl)
        pts_r.append(cr)
    return kept, pts_l, pts_r, size


def calibrate(pts_l, pts_r, size, board, square):
    obj = np.zeros((board[0] * board[1], 3), np.float32)
    obj[:, :2] = np.mgrid[0 : board[0], 0 : board[1]].T.reshape(-1, 2) * square
    objs = [obj] * len(pts_l)
    rms_l, m1, d1, _, _ = cv2.calibrateCamera(objs, pts_l, size, None, None)
    rms_r, m2, d2, _, _ = cv2.calibrateCamera(objs, pts_r, size, None, None)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-6)
    rms, m1, d1, m2, d2, r, t, e, f = cv2.stereoCalibrate(
        objs, pts_l, pts_r, m1, d1, m2, d2, size,
        criteria=crit, flags=cv2.CALIB_USE_INTRINSIC_GUESS)
    return dict(rms_left=rms_l, rms_right=rms_r, rms=rms, M1=m1, D1=d1, M2=m2, D2=d2, R=r, T=t,
                E=e, F=f)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--left", help="glob of left images")
    ap.add_argument("--right", help="glob of right images")
    ap.add_argument("--list", help="OpenCV image-list file (alternating left, right)")
    ap.add_argument("--board", type=parse_board, default=(9, 6), help="inner corners COLSxROWS")
    ap.add_argument("--square", type=float, default=1.0,
                    help="square side in metres (T comes out in this unit; default 1 = squares)")
    ap.add_argument("--alpha", type=float, default=-1.0,
                    help="stereoRectify alpha (-1 = OpenCV default scaling, 0 = only valid pixels)")
    ap.add_argument("--out", required=True, help="output YAML")
    a = ap.parse_args()

    if a.list:
        pairs = read_list(a.list)
    elif a.left and a.right:
        ls, rs = sorted(glob.glob(a.left)), sorted(glob.glob(a.right))
        if len(ls) != len(rs):
            sys.exit(f"{len(ls)} left images but {len(rs)} right images")
        pairs = list(zip(ls, rs))
    else:
        sys.exit("give --list or both --left and --right")
    kept, pts_l, pts_r, size = detect(pairs, a.board)
    if len(kept) < 3:
        sys.exit(f"only {len(kept)} usable pairs (need >= 3)")
    c = calibrate(pts_l, pts_r, size, a.board, a.square)
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(c["M1"], c["D1"], c["M2"], c["D2"], size,
                                                c["R"], c["T"], alpha=a.alpha)

    fs = cv2.FileStorage(a.out, cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", int(size[0]))
    fs.write("image_height", int(size[1]))
    fs.write("square_size", float(a.square))
    fs.write("units", "m" if a.square != 1.0 else "squares")
    fs.write("rms", float(c["rms"]))
    for k in ("M1", "D1", "M2", "D2", "R", "T", "E", "F"):
        fs.write(k, c[k])
    for k, v in (("R1", r1), ("R2", r2), ("P1", p1), ("P2", p2), ("Q", q)):
        fs.write(k, v)
    fs.release()

    baseline = float(np.linalg.norm(c["T"]))
    print(f"pairs used: {len(kept)} of {len(pairs)}; image {size[0]}x{size[1]}")
    print(f"RMS reprojection error: left {c['rms_left']:.4f} px, right {c['rms_right']:.4f} px, "
          f"stereo {c['rms']:.4f} px")
    print(f"f = {p1[0, 0]:.2f} px (rectified), baseline = {baseline:.5g} (units of --square)")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
