"""HaMeR's training start, `hamer_training_data/vitpose_backbone.pth` (ViTPose-H's backbone),
to a safetensors file whose keys are HaMeR's `backbone.*` names, for `backbone_init`.

The official code loads it with `backbone.load_state_dict(torch.load(path)['state_dict'])`:
the checkpoint is a dict whose `state_dict` maps the ViT's own parameter names (no prefix)
to tensors. The file is read with `torch.load(weights_only=True)`, which unpickles tensors
and plain containers only and runs no code from the file. Floating-point tensors are stored
as float32. The output is written to a temporary file and renamed.

usage: python convert_vitpose.py --pth vitpose_backbone.pth --out vitpose_backbone.safetensors
"""
import argparse
import os
import sys
import tempfile

import torch
from safetensors.torch import save_file


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pth", required=True)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    try:
        checkpoint = torch.load(args.pth, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any failure is reported with the file's name
        sys.exit(f"error: {args.pth}: cannot be read as a torch checkpoint: {e}")
    state = checkpoint.get("state_dict") if isinstance(checkpoint, dict) else None
    if not isinstance(state, dict) or not state:
        sys.exit(f"error: {args.pth}: expected a checkpoint dict with a non-empty 'state_dict' (HaMeR's vitpose_backbone.pth)")
    tensors = {}
    for key, value in state.items():
        if not isinstance(value, torch.Tensor):
            sys.exit(f"error: {args.pth}: state_dict[{key!r}] is a {type(value).__name__}, not a tensor")
        name = key[len("backbone."):] if key.startswith("backbone.") else key
        value = value.detach().contiguous()
        tensors["backbone." + name] = value.float() if value.is_floating_point() else value
    out_dir = os.path.dirname(os.path.abspath(args.out))
    fd, tmp = tempfile.mkstemp(dir=out_dir, suffix=".tmp")
    os.close(fd)
    try:
        save_file(tensors, tmp, metadata={"source": os.path.basename(args.pth), "format": "hamer backbone_init"})
        os.replace(tmp, args.out)
    except BaseException:
        os.unlink(tmp)
        raise
    print(f"wrote {args.out} ({len(tensors)} tensors)")


if __name__ == "__main__":
    main()
