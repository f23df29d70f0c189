"""Run under torchrun (2 CPU processes, gloo): which rows does each process see in one epoch?

It reads the shards the way ``vla0-data train`` does (``transformers.Trainer`` prepares the
loader with Accelerate and ``dispatch_batches=False``) and writes its rows to OUT/rank-K.json.
"""

import json
import sys
from pathlib import Path

from accelerate import Accelerator, DataLoaderConfiguration
from torch.utils.data import DataLoader

from vla0_data.shards import load_shards

shards, out, workers = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
acc = Accelerator(cpu=True, dataloader_config=DataLoaderConfiguration(dispatch_batches=False))
ds = load_shards(shards, masking=None)
cols = ["episode", "frame", *(["member"] if "member" in (ds.column_names or ()) else [])]  # a mixture's
ds = ds.select_columns(cols)
loader = acc.prepare(DataLoader(ds, batch_size=2, num_workers=workers))
rows = [
    [int(e), int(f), *([batch["member"][k]] if "member" in batch else [])]
    for batch in loader
    for k, (e, f) in enumerate(zip(batch["episode"], batch["frame"], strict=True))
]
(out / f"rank-{acc.process_index}.json").write_text(json.dumps(rows))
