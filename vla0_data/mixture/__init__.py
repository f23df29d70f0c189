"""Training mixtures: several shard folders (members), many robots, one training run.

``spec`` (the mixture file), ``sampling`` (shares, epoch rows, repeats, the interleave: pure),
``members`` (each member opened and checked, images compatible), ``manifest`` (``mixture.json``,
binding each member by digest), ``stream`` (the members interleaved as one
``datasets.IterableDataset``). ``load_shards`` opens a mixture folder through ``stream``.
"""
