"""Read a legacy (pre-1.6, non-zip) PyTorch checkpoint without torch.

The legacy format is a run of pickles: magic number, protocol version, system
info, the pickled object (tensors reference storages through persistent ids),
the list of storage keys, then each storage's raw bytes prefixed by its
element count (int64 little-endian). Only what a state dict needs is
supported: float/long storages and `_rebuild_tensor_v2`.
"""

import collections
import pickle
import struct

import numpy as np

MAGIC = 0x1950A86A20F9469CFC6C
DTYPES = {
    "FloatStorage": np.float32,
    "DoubleStorage": np.float64,
    "HalfStorage": np.float16,
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ByteStorage": np.uint8,
}


class _StorageType:
    def __init__(self, name):
        self.name = name


class _PendingTensor:
    """A tensor whose storage bytes are read after the object pickle."""

    def __init__(self, key, dtype, offset, size, stride):
        self.key, self.dtype, self.offset = key, dtype, offset
        self.size, self.stride = tuple(size), tuple(stride)


def _rebuild_tensor_v2(storage, offset, size, stride, *_rest):
    key, dtype = storage
    return _PendingTensor(key, dtype, offset, size, stride)


class _Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if module == "torch._utils" and name == "_rebuild_tensor_v2":
            return _rebuild_tensor_v2
        if module == "torch" and name in DTYPES:
            return _StorageType(name)
        if module == "collections" and name == "OrderedDict":
            return collections.OrderedDict
        raise pickle.UnpicklingError(f"unsupported global {module}.{name}")

    def persistent_load(self, pid):
        kind, storage_type, key, _location, _numel = pid[:5]
        if kind != "storage":
            raise pickle.UnpicklingError(f"unsupported persistent id {pid!r}")
        return (key, DTYPES[storage_type.name])


def load_state_dict(path):
    """Return {name: numpy array} from a legacy torch checkpoint."""
    with open(path, "rb") as f:
        if pickle.load(f) != MAGIC:
            raise ValueError(f"{path}: not a legacy torch checkpoint (bad magic)")
        if pickle.load(f) != 1001:
            raise ValueError(f"{path}: unsupported legacy protocol version")
        pickle.load(f)  # sys info
        obj = _Unpickler(f).load()
        keys = pickle.load(f)
        storages = {}
        for key in keys:
            (numel,) = struct.unpack("<q", f.read(8))
            dtype = _dtype_of(obj, key)
            nbytes = numel * np.dtype(dtype).itemsize
            data = f.read(nbytes)
            if len(data) != nbytes:
                raise ValueError(f"{path}: storage {key} truncated")
            storages[key] = np.frombuffer(data, dtype=dtype)
    out = collections.OrderedDict()
    for name, t in obj.items():
        if not isinstance(t, _PendingTensor):
            continue
        flat = storages[t.key]
        itemsize = flat.itemsize
        arr = np.lib.stride_tricks.as_strided(
            flat[t.offset:],
            shape=t.size,
            strides=tuple(s * itemsize for s in t.stride),
        )
        out[name] = np.array(arr, copy=True)
    return out


def _dtype_of(obj, key):
    for t in obj.values():
        if isinstance(t, _PendingTensor) and t.key == key:
            return t.dtype
    return np.float32
