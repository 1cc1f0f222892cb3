"""The training loop shared by the direction classifier (`classifier.py`) and the image-CNN
pipelines (`pipelines.py`): class-balanced sampling (`sampler_indices`), Adagrad, the validation
loss after every epoch, early stopping on it (the best epoch's weights are kept), and a time
budget.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F

from .net import NUM_CLASSES


def sampler_indices(y: np.ndarray, mode: str, gen: np.random.Generator) -> np.ndarray:
    """One epoch's sample order: class-balanced draws (`sampler`), the smallest class's count of
    each class (`undersample`, the thesis's way), or every sample once (`none`)."""
    n = len(y)
    present = [c for c in range(NUM_CLASSES) if (y == c).any()]
    if mode == "none":
        return gen.permutation(n)
    if mode == "undersample":
        k = min(int((y == c).sum()) for c in present)
        idx = np.concatenate([gen.choice(np.flatnonzero(y == c), k, replace=False) for c in present])
        return gen.permutation(idx)
    if mode == "sampler":
        w = np.zeros(n)
        for c in present:
            w[y == c] = 1.0 / (y == c).sum()
        return gen.choice(n, size=n, replace=True, p=w / w.sum())
    raise ValueError(f"unknown balance mode {mode!r}")


def fit(
    model: torch.nn.Module,
    forward: Callable[[torch.Tensor], torch.Tensor],
    y_tr: np.ndarray,
    val_batch: Callable[[int], torch.Tensor],
    y_va: np.ndarray,
    args,
    np_gen: np.random.Generator,
    make_batch: Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]],
    val_step: int = 256,
    train_mode: Callable[[], None] | None = None,
    extra_loss: Callable[[], torch.Tensor] | None = None,
) -> tuple[int, str, list]:
    """Trains `model` with `args` (`lr`, `epochs`, `batch`, `balance`, `patience`,
    `max_minutes`). `make_batch(idx, labels)` gives a training batch (augmented) and its labels,
    `forward` maps a batch to logits, `val_batch(j)` the validation inputs `j..j+val_step`.
    `train_mode` (default `model.train()`) switches to training mode at each epoch's start (a
    frozen part can stay in eval mode). `extra_loss()`, called right after each training batch's
    `forward`, adds an auxiliary term to that batch's loss (the classifier's free-distance head);
    early stopping still watches the validation cross-entropy alone. Returns (best epoch, why training stopped, history) and
    leaves the best epoch's weights in `model`, in eval mode."""
    opt = torch.optim.Adagrad([p for p in model.parameters() if p.requires_grad], lr=args.lr)
    best = (float("inf"), -1, None)
    history = []
    t_train = time.time()
    stopped = "epochs"
    yt = torch.from_numpy(y_tr)
    yv = torch.from_numpy(y_va)
    for epoch in range(args.epochs):
        (train_mode or model.train)()
        order = torch.from_numpy(sampler_indices(y_tr, args.balance, np_gen))
        tot_loss, tot_ok, seen = 0.0, 0, 0
        te = time.time()
        for i in range(0, len(order), args.batch):
            idx = order[i : i + args.batch]
            xb, yb = make_batch(idx, yt[idx])
            logits = forward(xb)
            loss = F.cross_entropy(logits, yb)
            if extra_loss is not None:
                loss = loss + extra_loss()
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot_loss += float(loss.detach()) * len(idx)
            tot_ok += int((logits.argmax(1) == yb).sum())
            seen += len(idx)
        model.eval()
        with torch.no_grad():
            vl = torch.cat([forward(val_batch(j)) for j in range(0, len(y_va), val_step)])
            val_loss = float(F.cross_entropy(vl, yv))
            val_acc = float((vl.argmax(1) == yv).float().mean())
        history.append({"epoch": epoch + 1, "loss": tot_loss / seen, "acc": tot_ok / seen, "val_loss": val_loss, "val_acc": val_acc})
        print(
            f"epoch {epoch + 1:3d}  loss {tot_loss / seen:.4f} acc {tot_ok / seen:.4f}  "
            f"val_loss {val_loss:.4f} val_acc {val_acc:.4f}  ({time.time() - te:.0f} s)",
            flush=True,
        )
        if val_loss < best[0]:
            best = (val_loss, epoch + 1, {k: v.clone() for k, v in model.state_dict().items()})
        elif epoch + 1 - best[1] >= args.patience:
            print(f"early stop: no better validation loss since epoch {best[1]}", flush=True)
            stopped = "early stopping"
            break
        spent = time.time() - t_train
        if args.max_minutes and spent + spent / (epoch + 1) > args.max_minutes * 60:
            print(f"time budget: stopping after epoch {epoch + 1} ({spent / 60:.1f} min)", flush=True)
            stopped = "time budget"
            break
    model.load_state_dict(best[2])
    model.eval()
    return best[1], stopped, history
