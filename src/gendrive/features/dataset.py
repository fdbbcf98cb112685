"""Torch access to a sample cache (`gendrive.features.cache`): memory-mapped, decoded in batches.

`CachedSamples` opens every stored array of a split with `numpy.load(mmap_mode="r")` (lazily, in each process
that reads, so it pickles cheaply into `DataLoader` workers) and decodes with `gendrive.features.codec`: reading a
batch is one slice (or one sorted fancy index) per stored array plus a few vectorised operations, never per-sample
parsing. Indexing with an int gives one sample (a dict of tensors, the spec's shapes and dtypes), so the dataset
works with any sampler, `torch.utils.data.DistributedSampler` included; indexing with a list, array or slice gives
a whole batch (leading axis B).

`make_dataloader` reads whole batches per index (`BlockBatchSampler` + `batch_size=None`): batches are made of
`block_size` consecutive samples (block_size 1: fully shuffled; block_size = batch_size: one contiguous slice per
batch, the fastest read), partitioned across DDP ranks like `DistributedSampler` does.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from gendrive.features.cache import KIND
from gendrive.features.codec import decode_batch, sample_codecs, stored_arrays
from gendrive.features.spec import FeatureConfig


class CachedSamples(Dataset):
    """One split of a sample cache.

    Args:
        cache: the cache directory.
        split: `train` or `val`.

    Attributes:
        config: the cache's feature config.
        manifest: the cache's manifest.
    """

    def __init__(self, cache: str | Path, split: str = "train"):
        self.root = Path(cache) / split
        manifest_path = Path(cache) / "manifest.json"
        if not manifest_path.exists():
            raise FileNotFoundError(f"{cache}: no manifest.json (not a finished `gendrive data cache` output)")
        self.manifest = json.loads(manifest_path.read_text())
        kind = self.manifest.get("kind") if isinstance(self.manifest, dict) else None
        if kind != KIND:
            raise ValueError(
                f"{cache}: not a sample cache (its manifest.json says {kind or 'nothing of its kind'}); "
                "build one with `gendrive data cache`"
            )
        if split not in self.manifest["samples"]:
            raise ValueError(f"{cache}: no split {split!r}; splits: {', '.join(self.manifest['samples'])}")
        self.split = split
        self.config = FeatureConfig.from_dict(self.manifest["config"])
        self.codecs = sample_codecs(self.config)
        self._stems = list(stored_arrays(self.config))
        self._length = len(self.manifest["samples"][split]["step"])
        self._arrays: dict[str, np.ndarray] | None = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_arrays"] = None  # each worker process maps the files itself
        return state

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        """The memory-mapped stored arrays (file stem -> (S, ...))."""
        if self._arrays is None:
            self._arrays = {stem: np.load(self.root / f"{stem}.npy", mmap_mode="r") for stem in self._stems}
            for stem, arr in self._arrays.items():
                if len(arr) != self._length:
                    raise ValueError(f"{self.root / stem}.npy has {len(arr)} rows, the manifest {self._length}")
        return self._arrays

    def __len__(self) -> int:
        return self._length

    def read(self, index: int | slice | Sequence[int] | np.ndarray) -> dict[str, np.ndarray]:
        """Decoded numpy arrays of a batch (leading axis B), in the order of `index`."""
        if isinstance(index, slice):
            stored = {stem: np.asarray(arr[index]) for stem, arr in self.arrays.items()}
            return decode_batch(self.codecs, stored)
        idx = np.asarray(index, dtype=np.int64).reshape(-1)
        idx = np.where(idx < 0, idx + self._length, idx)
        if len(idx) and (idx.min() < 0 or idx.max() >= self._length):
            raise IndexError(f"sample index out of range for {self._length} samples")
        if len(idx) > 1 and np.all(np.diff(idx) == 1):
            return self.read(slice(int(idx[0]), int(idx[-1]) + 1))
        order = np.argsort(idx, kind="stable")  # read in file order, hand back in the asked order
        stored = {stem: arr[idx[order]] for stem, arr in self.arrays.items()}
        inverse = np.empty_like(order)
        inverse[order] = np.arange(len(order))
        return {key: value[inverse] for key, value in decode_batch(self.codecs, stored).items()}

    def __getitem__(self, index) -> dict[str, torch.Tensor]:
        """An int: one sample (the spec's shapes); a list, array or slice: a batch (leading axis B)."""
        single = isinstance(index, (int, np.integer))
        batch = self.read([int(index)] if single else index)
        return {key: torch.from_numpy(value[0] if single else value) for key, value in batch.items()}

    def sample_info(self, index: int) -> dict:
        """The scenario id, step and frame of sample `index` (from the manifest)."""
        samples = self.manifest["samples"][self.split]
        return {name: samples[name][index] for name in ("scenario_id", "step", "frame")}


class BlockBatchSampler(Sampler[list[int]]):
    """Batches of sample indices built from blocks of consecutive samples, shuffled per epoch, split over ranks.

    Args:
        num_samples: dataset length.
        batch_size: samples per batch (a multiple of block_size).
        block_size: consecutive samples per block (1: every sample shuffled on its own).
        shuffle: shuffle the blocks every epoch (seeded by seed + epoch, the same on every rank).
        seed: base seed.
        drop_last: drop a last, smaller batch.
        rank, world_size: this process's share under DDP (defaults: torch.distributed when initialised, else 0/1);
            every rank gets the same number of batches (the list is padded by wrapping round, like
            `DistributedSampler`).
    """

    def __init__(
        self,
        num_samples: int,
        batch_size: int,
        block_size: int = 1,
        shuffle: bool = True,
        seed: int = 0,
        drop_last: bool = False,
        rank: int | None = None,
        world_size: int | None = None,
    ):
        if batch_size < 1 or block_size < 1 or batch_size % block_size:
            raise ValueError(f"batch_size {batch_size} must be a positive multiple of block_size {block_size}")
        dist = torch.distributed.is_available() and torch.distributed.is_initialized()
        self.rank = rank if rank is not None else (torch.distributed.get_rank() if dist else 0)
        self.world_size = world_size if world_size is not None else (torch.distributed.get_world_size() if dist else 1)
        self.num_samples, self.batch_size, self.block_size = num_samples, batch_size, block_size
        self.shuffle, self.seed, self.drop_last, self.epoch = shuffle, seed, drop_last, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def _all_batches(self) -> list[np.ndarray]:
        full = self.num_samples // self.block_size
        blocks = np.arange(full)
        if self.shuffle:
            blocks = np.random.default_rng(self.seed + self.epoch).permutation(blocks)
        if full * self.block_size < self.num_samples:  # a shorter last block goes last: batches stay aligned
            blocks = np.append(blocks, full)
        starts = blocks * self.block_size
        order = (starts[:, None] + np.arange(self.block_size)[None, :]).reshape(-1)
        order = order[order < self.num_samples]
        batches = [order[i : i + self.batch_size] for i in range(0, len(order), self.batch_size)]
        if self.drop_last and batches and len(batches[-1]) < self.batch_size:
            batches.pop()
        return batches

    def __len__(self) -> int:
        rounding = math.floor if self.drop_last else math.ceil
        return math.ceil(rounding(self.num_samples / self.batch_size) / self.world_size)

    def __iter__(self) -> Iterator[list[int]]:
        batches = self._all_batches()
        if not batches:
            return
        per_rank = math.ceil(len(batches) / self.world_size)
        padded = [batches[i % len(batches)] for i in range(per_rank * self.world_size)]
        for batch in padded[self.rank :: self.world_size]:
            yield batch.tolist()


def make_dataloader(
    cache: str | Path,
    split: str = "train",
    batch_size: int = 16,
    block_size: int = 1,
    shuffle: bool = True,
    seed: int = 0,
    drop_last: bool = False,
    num_workers: int = 0,
    rank: int | None = None,
    world_size: int | None = None,
    pin_memory: bool = False,
) -> DataLoader:
    """A `DataLoader` of batches (dicts of tensors with a leading axis B) from a sample cache.

    Args:
        cache: the cache directory.
        split: `train` or `val`.
        batch_size: B.
        block_size: consecutive samples read together (see `BlockBatchSampler`).
        shuffle, seed, drop_last: as for `BlockBatchSampler`; call `loader.sampler.set_epoch(e)` each epoch.
        num_workers: loader worker processes.
        rank, world_size: DDP share (default: from torch.distributed when initialised).
        pin_memory: pin batches for faster host-to-GPU copies.

    Example:
        >>> loader = make_dataloader("cache/womd", batch_size=16, num_workers=2)  # doctest: +SKIP
        >>> batch = next(iter(loader)); batch["agents"].shape  # doctest: +SKIP
        torch.Size([16, 100, 4, 7])
    """
    dataset = CachedSamples(cache, split)
    sampler = BlockBatchSampler(
        len(dataset), batch_size, block_size, shuffle, seed, drop_last, rank=rank, world_size=world_size
    )
    return DataLoader(
        dataset,
        sampler=sampler,
        batch_size=None,
        num_workers=num_workers,
        pin_memory=pin_memory,
        persistent_workers=num_workers > 0,
    )
