"""Text features: objm's ``ClipExtractor.encode_texts`` against bare open_clip ``encode_text``.

A prompt such as "A picture of a mug" is a dozen tokens padded to CLIP's context of 77.
objm runs the text tower only up to the batch's last end-of-text token
(:func:`objm_plugins.extractors.clip.encode_text_trimmed`: exact for a causal tower pooled at
that token, as openai-style CLIP is), where open_clip computes all 77 positions. Measured side
by side, at one batch size, on prompts objm really embeds — "A picture of a {}" for every
name of the shipped vocabulary file (LVIS v1's 1,203 categories, the bulk of what
``matcher.labels=vocabulary`` embeds once per model) — as medians of alternating repeats:

- bare open_clip: tokenise, ``model.encode_text``, normalise (what a user would write);
- objm: ``ClipExtractor.encode_texts`` (the same model object, so the same weights).

Printed: texts/s of each, their ratio, and the largest difference between the two sides'
unit vectors (they must agree to float rounding).

Usage::

    python benchmarks/text_encoding.py                     # ViT-B-32 (openai tag), every vocabulary name
    python benchmarks/text_encoding.py --texts 128 --repeats 3
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from _common import Goal, Record, alternating_medians, machine, median, print_records

MODEL, PRETRAINED = "ViT-B-32", "openai"  # conf/matcher/clip_semfeat.yaml
#: The agreement both sides must show (float rounding, not another model).
MAX_DIFFERENCE = 1e-5


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--texts", type=int, default=0, help="prompts timed (0: every vocabulary name)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--repeats", type=int, default=3, help="alternating repeats; the median is reported")
    p.add_argument("--device", default="cpu")
    return p


#: ``run(quick=True)``: 256 prompts, three repeats.
QUICK = ["--texts", "256", "--repeats", "3"]


def run(quick: bool) -> list[Record]:
    """The records of one measurement (``--quick``: 256 prompts)."""
    return measure(parser().parse_args(QUICK if quick else []))


def prompts(n: int) -> list[str]:
    """"A picture of a {}" for the first ``n`` names of the shipped vocabulary (0: all)."""
    import objm_plugins.data
    from objm.method.vocabulary import read_vocabulary

    vocabulary = read_vocabulary(Path(objm_plugins.data.__file__).with_name("vocabulary_lvis_v1.yaml"))
    names = [e.name.replace("_", " ") for e in vocabulary.entries]
    return [f"A picture of a {name}" for name in (names[:n] if n else names)]


def measure(args: argparse.Namespace) -> list[Record]:
    """Measure, print the detail lines, and return the records."""
    import torch

    from objm_plugins.extractors.clip import ClipExtractor

    texts = prompts(args.texts)
    ours = ClipExtractor(model=MODEL, pretrained=PRETRAINED, allow_random_weights=True, device=args.device,
                         batch_size=args.batch_size, precision="fp32")
    model, tokenizer = ours.model, ours._tokenizer

    def bare() -> np.ndarray:
        out = []
        with torch.inference_mode():
            for a in range(0, len(texts), args.batch_size):
                feats = model.encode_text(tokenizer(texts[a:a + args.batch_size]).to(ours.device)).float()
                out.append(torch.nn.functional.normalize(feats, dim=-1).cpu())
        return torch.cat(out).numpy()

    difference = float(np.abs(bare() - ours.encode_texts(texts)).max())
    lengths = tokenizer(texts).argmax(dim=-1) + 1
    times = alternating_medians({"bare open_clip encode_text": bare, "objm encode_texts": lambda: ours.encode_texts(texts)},
                                args.repeats)
    rate = {name: len(texts) / median(ts) for name, ts in times.items()}
    ratio = rate["objm encode_texts"] / rate["bare open_clip encode_text"]
    print(f"# text encoding: {MODEL}/{PRETRAINED} (random weights), {ours.device} fp32, {len(texts)} vocabulary "
          f"prompts (tokens to the end-of-text token: median {int(lengths.median())}, max {int(lengths.max())} of "
          f"{tokenizer(texts[:1]).shape[1]}), batch {args.batch_size}, median of {args.repeats}")
    print(f"# {machine()}")
    for name, r in rate.items():
        print(f"{name:28s} {r:9.1f} texts/s")
    print(f"RATIO objm / bare = {ratio:.2f}x; largest difference between the unit vectors {difference:.2e} "
          f"(goal <= {MAX_DIFFERENCE:g})")
    notes = (f"{len(texts)} 'A picture of a {{}}' prompts of the shipped vocabulary, {MODEL}/{PRETRAINED} random "
             f"weights, batch {args.batch_size}, median of {args.repeats}")
    return [Record(name="bare open_clip encode_text", figure=rate["bare open_clip encode_text"], unit="texts/s",
                   notes=notes),
            Record(name="objm encode_texts (to the last end-of-text token)", figure=rate["objm encode_texts"],
                   unit="texts/s", ratio=ratio, ratio_of="objm / bare open_clip texts/s", notes=notes),
            Record(name="largest difference between the two sides' unit vectors", figure=difference, unit="",
                   goal=Goal(f"<= {MAX_DIFFERENCE:g}", MAX_DIFFERENCE, "<="), notes=notes)]


def main() -> None:
    print_records(measure(parser().parse_args()))


if __name__ == "__main__":
    main()
