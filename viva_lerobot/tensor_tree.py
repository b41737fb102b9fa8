"""Nested containers of tensors (an optimiser's state_dict, an agent's, RNG states) as two files that no
reader turns into code: `<stem>.safetensors` holds the tensors, `<stem>.json` the structure around them.

Why not torch.save: its file is a pickle, and loading a pickle is running a program, even through
`weights_only=True` (a restricted unpickler: safer, still a pickle parser on a file that may have been
swapped). The guide's rule is safetensors for every checkpoint; safetensors stores flat name -> tensor
maps only, so the structure (dicts with int keys, tuples, lists, numbers, strings) goes to JSON beside it.

The JSON encoding: a tensor is {"$tensor": "<name in the safetensors file>"}; a tuple is {"$tuple": [...]};
a dict whose keys are not all strings (an optimiser's state is keyed by parameter index), or that has a
key starting with "$", is {"$items": [[key, value], ...]}; lists, str, int, float (inf and nan as JSON's
Infinity / NaN), bool and None are themselves. Anything else is refused when saving.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from viva_lerobot.errors import VivaError

TENSORS_SUFFIX = ".safetensors"
STRUCTURE_SUFFIX = ".json"
_KEY_TYPES = (str, int, float, bool, type(None))


def tree_files(stem: Path) -> tuple[Path, Path]:
    """(the tensors' file, the structure's file) of a tree saved at `stem`."""
    stem = Path(stem)
    return stem.with_name(stem.name + TENSORS_SUFFIX), stem.with_name(stem.name + STRUCTURE_SUFFIX)


def save_tree(obj, stem: Path) -> tuple[Path, Path]:
    """Write `obj` as `<stem>.safetensors` + `<stem>.json`; returns both paths. Not atomic by itself:
    callers write into a temporary folder and move the folder into place."""
    tensors: dict[str, torch.Tensor] = {}

    def enc(x, where: str):
        if isinstance(x, torch.Tensor):
            name = str(len(tensors))
            # a copy of each: safetensors refuses tensors that share memory (views of one buffer)
            tensors[name] = x.detach().to("cpu", copy=True).contiguous()
            return {"$tensor": name}
        if isinstance(x, bool) or x is None or isinstance(x, (int, float, str)):
            return x
        if isinstance(x, tuple):
            return {"$tuple": [enc(v, f"{where}[{i}]") for i, v in enumerate(x)]}
        if isinstance(x, list):
            return [enc(v, f"{where}[{i}]") for i, v in enumerate(x)]
        if isinstance(x, dict):
            if all(isinstance(k, str) and not k.startswith("$") for k in x):
                return {k: enc(v, f"{where}.{k}") for k, v in x.items()}
            for k in x:
                if not isinstance(k, _KEY_TYPES):
                    raise TypeError(f"{where}: a dict key of type {type(k).__name__} cannot be saved")
            return {"$items": [[k, enc(v, f"{where}[{k!r}]")] for k, v in x.items()]}
        raise TypeError(f"{where}: a {type(x).__name__} cannot be saved in a tensor tree "
                        "(tensors, dicts, lists, tuples, numbers, strings and None only)")

    structure = enc(obj, "tree")
    tensor_path, structure_path = tree_files(stem)
    save_file(tensors, str(tensor_path))
    structure_path.write_text(json.dumps(structure))
    return tensor_path, structure_path


def load_tree(stem: Path, device: str | torch.device = "cpu"):
    """The object `save_tree` wrote at `stem`. VivaError naming the file when a file is missing, is not
    what save_tree writes, or names a tensor the other file lacks."""
    tensor_path, structure_path = tree_files(stem)
    for p in (tensor_path, structure_path):
        if not p.is_file():
            raise VivaError(f"{p}: missing")
    try:
        tensors = load_file(str(tensor_path), device=str(device))
    except Exception as e:  # safetensors' own errors: a header that does not parse, a size that does not add up
        raise VivaError(f"{tensor_path}: not a readable safetensors file ({type(e).__name__}: "
                        f"{' '.join(str(e).split())[:200]})") from e
    try:
        structure = json.loads(structure_path.read_bytes())
    except (ValueError, RecursionError) as e:  # not JSON, not UTF-8, or nested past what Python parses
        raise VivaError(f"{structure_path}: not the JSON a tensor tree writes ({type(e).__name__})") from e

    def dec(x):
        if isinstance(x, list):
            return [dec(v) for v in x]
        if not isinstance(x, dict):
            return x
        if set(x) == {"$tensor"}:
            name = x["$tensor"]
            if not isinstance(name, str) or name not in tensors:
                raise VivaError(f"{structure_path}: names a tensor {name!r} that {tensor_path.name} does not hold")
            return tensors[name]
        if set(x) == {"$tuple"} and isinstance(x["$tuple"], list):
            return tuple(dec(v) for v in x["$tuple"])
        if set(x) == {"$items"} and isinstance(x["$items"], list):
            out = {}
            for pair in x["$items"]:
                if not (isinstance(pair, list) and len(pair) == 2 and isinstance(pair[0], _KEY_TYPES)):
                    raise VivaError(f"{structure_path}: a dict entry {str(pair)[:80]} is not a [key, value] pair")
                out[pair[0]] = dec(pair[1])
            return out
        if any(isinstance(k, str) and k.startswith("$") for k in x):
            raise VivaError(f"{structure_path}: an entry {str(x)[:80]} is none of the forms a tensor tree writes")
        return {k: dec(v) for k, v in x.items()}

    try:
        obj = dec(structure)
    except RecursionError as e:
        raise VivaError(f"{structure_path}: nested deeper than a tensor tree is") from e
    return obj

