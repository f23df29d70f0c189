"""A trained VLA-0 policy: constrained generation, decoding, and temporal ensembling.

As in the official model file, the whole "action head" is the codec's two functions and a
logits processor that allows only the ten digits, the space and end-of-sequence.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vla0_data.core.codec import DecodeStatus
from vla0_data.core.ensemble import TemporalEnsembler, Weighting
from vla0_data.core.prompt import prompt_messages
from vla0_data.errors import Vla0Error, in_one_line
from vla0_data.shards.manifest import RUN_MANIFEST, Manifest, read_manifest_file
from vla0_data.shards.tiling import compose
from vla0_data.train.augment import AugmentConfig, augment
from vla0_data.train.tokens import char_token_ids


def action_logits_processor(allowed: Sequence[int]) -> Any:
    import torch
    from transformers import LogitsProcessor

    class ActionTokensOnly(LogitsProcessor):
        def __init__(self) -> None:
            self.mask: Any = None

        def __call__(self, input_ids: Any, scores: Any) -> Any:
            if (
                self.mask is None
                or self.mask.shape[-1] != scores.shape[-1]
                or self.mask.device != scores.device
            ):
                self.mask = torch.full(
                    (scores.shape[-1],), float("-inf"), device=scores.device, dtype=scores.dtype
                )
                self.mask[list(allowed)] = 0.0
            return scores + self.mask

    return ActionTokensOnly()


@contextmanager
def allowed_logits_only(model: Any, allowed: Sequence[int]) -> Iterator[None]:
    """Within the block, ``model``'s output layer projects onto the ``allowed`` tokens only and
    gives every other token -inf, which is what the logits processor leaves of them anyway.

    At each generated token the output layer is a matrix of the whole vocabulary (151 k rows for
    Qwen) times the hidden state: most of a small model's decoding time on a CPU, and a large
    share of a 3B model's, for logits of which thirteen survive the processor. The allowed rows
    are the same weights, so the greedy choice is the full layer's (up to float rounding). A
    model whose output layer is not a plain ``Linear`` (quantised, adapted) keeps its own."""
    import torch

    head = model.get_output_embeddings() if hasattr(model, "get_output_embeddings") else None
    if type(head) is not torch.nn.Linear:
        yield
        return
    idx = torch.tensor(sorted(set(allowed)), dtype=torch.long, device=head.weight.device)

    class AllowedRows(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.weight = torch.nn.Parameter(head.weight.detach()[idx], requires_grad=False)
            self.bias = None if head.bias is None else torch.nn.Parameter(head.bias.detach()[idx])

        def forward(self, hidden: Any) -> Any:
            kept = torch.nn.functional.linear(hidden, self.weight, self.bias)
            out = kept.new_full((*kept.shape[:-1], head.out_features), float("-inf"))
            out[..., idx] = kept
            return out

    model.set_output_embeddings(AllowedRows())
    try:
        yield
    finally:
        model.set_output_embeddings(head)


@dataclass
class Prediction:
    actions: np.ndarray  # (H, D) physical units
    text: str
    status: DecodeStatus


@dataclass(frozen=True)
class Head:
    """What decoding one member's actions takes: its manifest (stats, H, D, B, prompt, cameras)
    and, in a mixture, its name, robot and task prefix."""

    manifest: Manifest
    name: str = ""
    robot: str = ""
    task_prefix: str = ""

    @property
    def codec(self) -> Any:
        return self.manifest.codec()

    @property
    def system(self) -> str:
        return self.manifest.action.system_prompt

    @property
    def cameras(self) -> list[str]:
        return list(self.manifest.image.cameras)


class Vla0Policy:
    """A trained policy. One trained on a mixture has one :class:`Head` per member, and every
    call that decodes names the member (``member=``) or its robot (``robot=``)."""

    def __init__(
        self,
        model: Any,
        processor: Any,
        manifest: Manifest | None,
        device: str | None = None,
        heads: Sequence[Head] = (),
        augmentation: AugmentConfig | None = None,
    ) -> None:
        """``augmentation``: what the model was trained with (``vla0_train_config.json``; the
        default's when None): its centre crop is applied to every observation, so the model
        sees images framed as in training: cropped where it trained on random crops, whole
        where it trained without augmentation."""
        import torch

        self.model = model.eval()
        self.processor = processor
        if not heads:
            if manifest is None:
                raise Vla0Error("a policy needs a manifest or a head per mixture member")
            heads = (Head(manifest),)
        self.heads: dict[str, Head] = {h.name: h for h in heads}
        self.device = device or ("cuda" if torch.cuda.is_available() else "cpu")
        self.model.to(self.device)
        tok = processor.tokenizer
        ends = {tok.convert_tokens_to_ids("<|im_end|>"), tok.eos_token_id, tok.pad_token_id}
        self.end_ids = sorted(i for i in ends if i is not None)
        chars = char_token_ids(tok)  # refuses a tokenizer that merges digits
        self._allowed = (*(chars[c] for c in "0123456789 "), *self.end_ids)
        self._processor = action_logits_processor(self._allowed)
        self.augmentation = augmentation if augmentation is not None else AugmentConfig()
        self.ensembler: TemporalEnsembler | None = None
        self._active: Head | None = None

    @property
    def is_mixture(self) -> bool:
        return len(self.heads) > 1 or "" not in self.heads

    def head(self, robot: str | None = None, member: str | None = None) -> Head:
        """The member a prediction is decoded for: by name, by robot, or the only one."""
        listed = ", ".join(f"{h.name} (robot {h.robot})" for h in self.heads.values() if h.name)
        if member is not None:
            if member not in self.heads or not self.is_mixture:
                raise Vla0Error(
                    f"unknown member {member!r}: the policy was trained on {listed or 'no mixture'}"
                )
            return self.heads[member]
        if robot is not None:
            found = [h for h in self.heads.values() if h.robot == robot]
            if not found or not self.is_mixture:
                raise Vla0Error(
                    f"unknown robot {robot!r}: the policy was trained on {listed or 'no mixture'}"
                )
            if len({h.manifest.binding_sha256 for h in found}) > 1:
                names = ", ".join(h.name for h in found)
                raise Vla0Error(
                    f"robot {robot!r} is members {names}, each with its own stats: say which with member= "
                    "(--member)"
                )
            return found[0]
        if self.is_mixture:
            raise Vla0Error(
                f"the policy was trained on a mixture ({listed}): say which member's stats decode its "
                "predictions with robot= or member= (--robot or --member)"
            )
        return self.heads[""]

    # The single-dataset policy's decoder, as attributes (a mixture's: ask head()).
    @property
    def manifest(self) -> Manifest:
        return self.head().manifest

    @property
    def codec(self) -> Any:
        return self.head().codec

    @property
    def system(self) -> str:
        return self.head().system

    @property
    def cameras(self) -> list[str]:
        return self.head().cameras

    @property
    def tile(self) -> tuple[int, int]:
        return self.head().manifest.tile

    def split_tiles(
        self, image: Any, robot: str | None = None, member: str | None = None
    ) -> dict[str, np.ndarray]:
        """A shard image (cameras tiled left to right) back into one image per camera."""
        h = self.head(robot, member)
        arr = np.asarray(image)
        w = h.manifest.tile[0]
        return {c: arr[:, k * w : (k + 1) * w] for k, c in enumerate(h.cameras)}

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike[str], device: str | None = None) -> Vla0Policy:
        """A folder written by ``vla0-data train``: weights, tokenizer, and the shards' manifest
        (for a mixture, every member's)."""
        import transformers  # noqa: F401  # the train extra: where it is missing, that is said first

        from vla0_data.mixture.manifest import RUN_MIXTURE
        from vla0_data.models.families import family_of
        from vla0_data.models.qwen import load_tokenizer

        root = Path(path)
        if (root / RUN_MIXTURE).exists():
            heads = run_heads(root)
            first = heads[0].manifest
        else:
            manifest_path = root / RUN_MANIFEST
            if not manifest_path.exists():
                raise Vla0Error(f"{root}: no {RUN_MANIFEST}; not a folder written by vla0-data train")
            first = read_manifest_file(manifest_path)
            heads = [Head(first)]
        pixels = max(first.image.width * first.image.height, 28 * 28)
        model = load_model(root)
        family = family_of(model)
        processor = family.build_processor(load_tokenizer(root, family), pixels, pixels)
        return cls(model, processor, None, device, heads, trained_augmentation(root))

    def _inputs(
        self, images: Sequence[Mapping[str, np.ndarray]], instructions: Sequence[str], h: Head
    ) -> Any:
        texts, pil = [], []
        cameras = h.cameras
        for imgs, instr in zip(images, instructions, strict=True):
            missing = [c for c in cameras if c not in imgs]
            if missing:
                raise Vla0Error(f"observation lacks camera(s) {missing}; the policy was trained on {cameras}")
            if cameras:
                tiled = compose(imgs, cameras, h.manifest.tile)
                pil.append(augment(tiled, len(cameras), self.augmentation, rng=None))  # centre crop
            messages = prompt_messages(h.system, h.task_prefix + instr, n_images=1 if cameras else 0)
            texts.append(
                self.processor.apply_chat_template(messages, tokenize=False, add_generation_prompt=True)
            )
        self.processor.tokenizer.padding_side = "left"
        return self.processor(text=texts, images=pil or None, return_tensors="pt", padding=True).to(
            self.device
        )

    def predict_batch(
        self,
        images: Sequence[Mapping[str, np.ndarray]],
        instructions: Sequence[str],
        greedy: bool = True,
        robot: str | None = None,
        member: str | None = None,
    ) -> list[Prediction]:
        """Generate and decode with the stats of the member asked about (a mixture's member puts
        its task prefix before each instruction, as in training)."""
        import torch

        h = self.head(robot, member)
        codec = h.codec
        inputs = self._inputs(images, instructions, h)
        with torch.no_grad(), allowed_logits_only(self.model, self._allowed):
            out = self.model.generate(
                **inputs,
                max_new_tokens=codec.max_chars + 1,
                do_sample=not greedy,
                logits_processor=[self._processor],
                eos_token_id=self.end_ids,
                pad_token_id=self.processor.tokenizer.pad_token_id,
            )
        new = out[:, inputs["input_ids"].shape[1] :]
        texts = self.processor.tokenizer.batch_decode(new, skip_special_tokens=True)
        return [
            Prediction(r.actions, t, r.status) for t, r in zip(texts, codec.decode_batch(texts), strict=True)
        ]

    def predict(
        self,
        images: Mapping[str, np.ndarray],
        instruction: str,
        robot: str | None = None,
        member: str | None = None,
    ) -> Prediction:
        return self.predict_batch([images], [instruction], robot=robot, member=member)[0]

    def reset(
        self,
        weighting: Weighting = "official",
        execution_horizon: int = 1,
        robot: str | None = None,
        member: str | None = None,
    ) -> None:
        """Start a new episode for :meth:`step` (of a mixture's policy, for one member)."""
        self._active = self.head(robot, member)
        codec = self._active.codec
        self.ensembler = TemporalEnsembler(
            codec.horizon, codec.dims, weighting, execution_horizon=execution_horizon
        )

    def step(self, images: Mapping[str, np.ndarray], instruction: str) -> np.ndarray:
        """Closed loop: the (D,) action to execute now (queries the model when the ensembler needs it)."""
        if self.ensembler is None:
            self.reset()
        assert self.ensembler is not None
        assert self._active is not None
        h = self._active
        chunk = (
            self.predict(images, instruction, member=h.name or None).actions
            if self.ensembler.needs_query
            else None
        )
        return self.ensembler.step(chunk)


def load_model(root: Path) -> Any:
    """The model of a run folder, or one line saying why not: a run still training (or killed)
    has its manifest and checkpoints but no weights of its own yet; damaged weights name their
    file."""
    from safetensors import SafetensorError
    from transformers import AutoModelForImageTextToText

    from vla0_data.train.resume import FULL_WEIGHTS

    if not any((root / w).is_file() for w in FULL_WEIGHTS):
        raise Vla0Error(
            f"{root}: no model weights (model.safetensors): the training has not finished; rerun "
            "its vla0-data train command to resume it"
        )
    try:
        return AutoModelForImageTextToText.from_pretrained(str(root))
    except (OSError, ValueError, SafetensorError) as e:
        raise Vla0Error(f"{root}: cannot load its model: {in_one_line(e)}") from None


TRAIN_CONFIG = "vla0_train_config.json"  # the training's config, as vla0-data train writes it


def trained_augmentation(root: Path) -> AugmentConfig | None:
    """The image augmentation a run folder's model was trained with; None where the folder does
    not say (a model trained elsewhere: the default's centre crop applies)."""
    from dataclasses import fields

    from vla0_data.io.jsonfile import read_json

    if not (root / TRAIN_CONFIG).is_file():
        return None
    doc = read_json(root / TRAIN_CONFIG).get("augmentation")
    if not isinstance(doc, dict):
        return None
    names = {f.name for f in fields(AugmentConfig)}
    return AugmentConfig(**{k: v for k, v in doc.items() if k in names})


def run_heads(root: Path) -> list[Head]:
    """A mixture run's heads: its copy of the mixture manifest and each member's manifest, every
    one checked against the binding the mixture recorded."""
    from vla0_data.io.jsonfile import read_json
    from vla0_data.mixture.manifest import RUN_MEMBERS, RUN_MIXTURE
    from vla0_data.mixture.members import manifest_digest

    doc = read_json(root / RUN_MIXTURE, schema="mixture_manifest")
    heads = []
    for m in doc["members"]:
        path = root / RUN_MEMBERS / f"{m['name']}.json"
        if not path.exists():
            raise Vla0Error(f"{root}: no {RUN_MEMBERS}/{m['name']}.json for member {m['name']!r}")
        man = read_manifest_file(path)
        if manifest_digest(man) != m["manifest_digest"]:
            raise Vla0Error(f"{path}: member {m['name']!r}: not the manifest {RUN_MIXTURE} was trained with")
        heads.append(Head(man, m["name"], m["robot"], m["task_prefix"]))
    return heads
