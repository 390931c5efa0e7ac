"""Dense (fully connected) autoencoders of the paper, Sec 3.2 (AE) and Sec 3.3 (VAE).

Encoder: 3N -> h0 -> h1 -> d (or 2d: mean and log-variance), LeakyReLU on the first two
layers, linear output. Decoder: d -> h1 -> h0 -> 3N, LeakyReLU, LeakyReLU, tanh. The data
is the mean shape removed and divided by `scale` = 1.1 x the largest absolute residual
coordinate of the training frames, so targets lie in [-0.91, 0.91], inside tanh's range.

Hidden widths are not given in the paper; (h0, h1) = (300, 128) is derived from its Table 2
decoder sizes (docs/codecs.md: 4 bytes x (d·h1 + h1 + h1·h0 + h0 + h0·3N + 3N) gives Dan
12.6 MB, Roxanne 9.2 MB, Thomas 18.3 MB, matching all three to 0.1 MB).

Loss (Eq 4): mean over the batch and the vertices of the squared vertex distance, plus, for
the VAE, KL(q(z|x) || N(0, I)) summed over the batch and latent dims divided by
ω = batch size × number of vertices. Optimiser: SGD, momentum 0.9, lr 1e-3 (the paper's);
`optimizer=adam` is a non-paper option that actually converges on CPU budgets."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from dynsurf.codec.arrays import (
    load_arrays,
    load_codec_json,
    save_arrays,
    save_codec_json,
)
from dynsurf.codec.base import (
    Codec,
    FitConfig,
    FitInfo,
    Option,
    OptionValue,
    ProgressFn,
    parse_options,
    training_frames,
)
from dynsurf.codec.dense.torch_fit import Share, fit_torch_model
from dynsurf.errors import FormatError, InputError

SCALE_MARGIN = 1.1
_HIDDEN = "two positive widths like 300,128"


def _widths(value: object) -> tuple[int, int]:
    """(h0, h1) from "300,128" (or "300x128"); ValueError otherwise."""
    parts = [p for p in str(value).replace("x", ",").split(",") if p.strip()]
    h = [int(p) for p in parts]
    if len(h) != 2 or min(h) < 1:
        raise ValueError(f"need {_HIDDEN}")
    return h[0], h[1]


def parse_hidden(value: object) -> tuple[int, int]:
    try:
        return _widths(value)
    except ValueError:
        raise InputError(f"hidden must be {_HIDDEN}, got {value!r}") from None


#: `--opt` settings of the dense codecs (docs/codecs.md, "Options of the dense codecs")
OPTIONS: tuple[Option, ...] = (
    Option("optimizer", str, "sgd", "sgd (paper, momentum) or adam", choices=("sgd", "adam")),
    Option("lr", float, 1e-3, "learning rate", low=0.0),
    Option("momentum", float, 0.9, "SGD momentum", low=0.0, high=1.0),
    Option("batch_size", int, 32, "mini-batch (also --batch-size)", low=1),
    Option("patience", int, 1000, "epochs without validation improvement before stopping "
           "(0 = never)", low=0),
    Option("hidden", str, "300,128", "widths h0, h1",
           convert=lambda v: ",".join(map(str, _widths(v))), expects=_HIDDEN),
    Option("leaky", float, 0.01, "LeakyReLU negative slope", low=0.0),
    Option("dtype", str, "float32", "decoder storage precision (float16 halves it)",
           choices=("float16", "float32")),
    Option("checkpoint_every", float, 60.0, "seconds between checkpoints", low=0.0),
    Option("epochs", int, 10_000, "default epoch budget when neither --epochs nor --minutes "
           "is given", low=1),
)
_OPTION_NAMES = tuple(o.name for o in OPTIONS)


def _number(value: OptionValue) -> float:
    """A parsed numeric option (ints and floats only reach here)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"expected a number, got {value!r}")
    return float(value)


class DenseAutoencoder(nn.Module):
    """The paper's three-layer encoder and decoder; `variational` doubles the encoder output."""

    def __init__(self, num_coords: int, latent_dim: int, hidden: tuple[int, int],
                 variational: bool, leaky: float = 0.01):
        super().__init__()
        h0, h1 = hidden
        self.latent_dim = latent_dim
        self.variational = variational
        out = 2 * latent_dim if variational else latent_dim
        self.encoder = nn.Sequential(
            nn.Linear(num_coords, h0), nn.LeakyReLU(leaky),
            nn.Linear(h0, h1), nn.LeakyReLU(leaky),
            nn.Linear(h1, out),
        )
        self.decoder = nn.Sequential(
            nn.Linear(latent_dim, h1), nn.LeakyReLU(leaky),
            nn.Linear(h1, h0), nn.LeakyReLU(leaky),
            nn.Linear(h0, num_coords), nn.Tanh(),
        )

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        h = self.encoder(x)
        if self.variational:
            mu, logvar = h.chunk(2, dim=-1)
            return mu, logvar
        return h, None


class DenseCodec(Codec):
    """Shared implementation of `paper` (VAE) and `ae`; subclasses set `variational`."""

    name: ClassVar[str] = "dense"
    variational: ClassVar[bool] = True
    data_parallel: ClassVar[bool] = True  # DDP under torchrun (torch_fit, codec/dense/ddp.py)

    def __init__(self, net: DenseAutoencoder, mean: np.ndarray, scale: float,
                 options: Mapping[str, OptionValue]):
        self.net = net.cpu().eval()
        self.mean = np.asarray(mean, np.float32).reshape(-1)
        self.scale = float(scale)
        self.options = dict(options)
        self.fit_info: FitInfo = {}
        self._device = torch.device("cpu")
        self._mean_t = torch.from_numpy(self.mean)

    # ------------------------------------------------------------ properties
    @property
    def latent_dim(self) -> int:
        return int(self.net.latent_dim)

    @property
    def num_vertices(self) -> int:
        return int(self.mean.shape[0] // 3)

    def to(self, device: str | torch.device) -> DenseCodec:
        """Run encode/decode on `device` (e.g. "cuda" for a player)."""
        self._device = torch.device(device)
        self.net.to(self._device)
        self._mean_t = self._mean_t.to(self._device)
        return self

    # ------------------------------------------------------------ fitting
    @classmethod
    def resolve_options(cls, config: FitConfig) -> dict[str, OptionValue]:
        """Every option (`OPTIONS`), `config.options` parsed over the defaults;
        `config.batch_size` (`--batch-size`) overrides the `batch_size` option."""
        given = dict(config.options)
        if config.batch_size is not None:
            given["batch_size"] = config.batch_size
        return parse_options(cls.name, OPTIONS, given)

    @classmethod
    def fit(
        cls,
        train: np.ndarray,
        val: np.ndarray | None,
        faces: np.ndarray,
        config: FitConfig,
        progress: ProgressFn | None = None,
    ) -> DenseCodec:
        """Train on centred frames `train (F, N, 3)` float32 (`val (V, N, 3)` for early
        stopping); see `Codec.fit`."""
        o = cls.resolve_options(config)
        train = training_frames(train)
        F, N, _ = train.shape
        x = train.reshape(F, 3 * N)
        mean = x.astype(np.float64).mean(axis=0).astype(np.float32)
        scale = float(np.abs(x - mean).max()) * SCALE_MARGIN or 1.0
        torch.manual_seed(config.seed)
        net = DenseAutoencoder(3 * N, int(config.latent_dim), parse_hidden(o["hidden"]),
                               cls.variational, _number(o["leaky"]))
        xt = torch.from_numpy((x - mean) / scale)
        vt = None
        if val is not None and len(val):
            v = np.asarray(val, np.float32).reshape(len(val), 3 * N)
            vt = torch.from_numpy((v - mean) / scale)

        def frame_error(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
            d = (pred - target).reshape(len(pred), N, 3)
            return d.norm(dim=-1).mean(dim=1) * scale

        def loss_fn(m: DenseAutoencoder, batch: torch.Tensor, part: Share
                    ) -> tuple[torch.Tensor, torch.Tensor]:
            mu, logvar = m.encode(batch)  # logvar is None exactly when not variational
            z = mu
            if logvar is not None:  # the whole global batch's noise, this rank's rows of it
                eps = torch.randn((part.total, mu.shape[1]), dtype=mu.dtype, device=mu.device)
                z = mu + eps[part.lo : part.hi] * torch.exp(0.5 * logvar)
            pred = m.decoder(z)
            recon = ((pred - batch) ** 2).reshape(len(batch), N, 3).sum(-1).mean()
            loss = recon
            if logvar is not None:
                kl = -0.5 * torch.sum(1 + logvar - mu.pow(2) - logvar.exp())
                loss = recon + kl / (len(batch) * N)
            return loss, frame_error(pred.detach(), batch)

        def error_fn(m: DenseAutoencoder, batch: torch.Tensor) -> torch.Tensor:
            mu, _ = m.encode(batch)
            return frame_error(m.decoder(mu), batch)

        result = fit_torch_model(
            net, loss_fn, xt, vt, config, progress, error_fn=error_fn,
            optimizer=str(o["optimizer"]), lr=_number(o["lr"]), momentum=_number(o["momentum"]),
            batch_size=int(_number(o["batch_size"])), default_epochs=int(_number(o["epochs"])),
            patience=None if _number(o["patience"]) <= 0 else int(_number(o["patience"])),
            checkpoint_every_s=_number(o["checkpoint_every"]),
            fingerprint={"codec": cls.name, "latent": int(config.latent_dim),
                         "hidden": o["hidden"], "optimizer": o["optimizer"],
                         "lr": _number(o["lr"]), "batch_size": int(_number(o["batch_size"]))},
        )
        codec = cls(net, mean, scale, o)
        codec._round_decoder()
        codec.fit_info = result.info()
        return codec

    def _round_decoder(self) -> None:
        """Make the in-memory decoder exactly what `save` stores (float16 when asked)."""
        if self.options.get("dtype") == "float16":
            with torch.no_grad():
                for p in self.net.decoder.parameters():
                    p.copy_(p.half().float())

    # ------------------------------------------------------------ encode / decode
    @torch.no_grad()
    def encode(self, frames: np.ndarray) -> np.ndarray:
        """Centred frames `(T, N, 3)` (or `(N, 3)`) -> latents `(T, d)` (or `(d,)`) float32: the
        posterior mean."""
        f = np.asarray(frames, np.float32)
        single = f.ndim == 2
        x = torch.from_numpy(np.array(f.reshape(1 if single else len(f), -1))).to(self._device)
        mu, _ = self.net.encode((x - self._mean_t) / self.scale)
        z = mu.cpu().numpy().astype(np.float32)
        return z[0] if single else z

    @torch.no_grad()
    def decode(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` (or `(d,)`) -> centred frames `(T, N, 3)` (or `(N, 3)`) float32."""
        z = np.asarray(latents, np.float32)
        single = z.ndim == 1
        zt = torch.from_numpy(np.atleast_2d(z)).to(self._device)
        x = self.net.decoder(zt) * self.scale + self._mean_t
        out = x.cpu().numpy().reshape(len(zt), -1, 3)
        return out[0] if single else out

    # ------------------------------------------------------------ storage
    def _stored_dtype(self) -> np.dtype:
        return np.dtype(str(self.options.get("dtype", "float32")))

    def _decoder_arrays(self) -> dict[str, np.ndarray]:
        dt = self._stored_dtype()
        arrays = {f"decoder.{k}": v.detach().cpu().numpy().astype(dt)
                  for k, v in self.net.decoder.state_dict().items()}
        arrays["mean"] = self.mean
        arrays["scale"] = np.array([self.scale], np.float32)
        return arrays

    def nbytes(self) -> int:
        return int(sum(a.nbytes for a in self._decoder_arrays().values()))

    def save(self, directory: Path) -> None:
        directory = Path(directory)
        save_arrays(directory / "decoder.npz", self._decoder_arrays())
        save_arrays(directory / "encoder.npz",
                    {f"encoder.{k}": v.detach().cpu().numpy().astype(np.float32)
                     for k, v in self.net.encoder.state_dict().items()})
        save_codec_json(directory, self.name, self.config())

    @classmethod
    def load(cls, directory: Path) -> DenseCodec:
        directory = Path(directory)
        cfg = load_codec_json(directory, cls.name)
        dec = load_arrays(directory / "decoder.npz")
        enc = load_arrays(directory / "encoder.npz")
        try:
            mean, scale = dec.pop("mean"), float(dec.pop("scale")[0])
            net = DenseAutoencoder(int(mean.shape[0]), int(cfg["latent_dim"]),
                                   parse_hidden(cfg["hidden"]), cls.variational,
                                   float(cfg.get("leaky", 0.01)))
            state = {k: torch.from_numpy(v.astype(np.float32)) for k, v in {**dec, **enc}.items()}
            net.load_state_dict(state)
        except (KeyError, RuntimeError, ValueError) as e:
            raise FormatError(f"{directory}: codec files do not match codec.json ({e})") from e
        options = {k: cfg[k] for k in _OPTION_NAMES if k in cfg}
        return cls(net, mean, scale, options)

    def config(self) -> dict[str, Any]:
        return {"latent_dim": self.latent_dim, "variational": self.variational,
                **{k: self.options[k] for k in _OPTION_NAMES if k in self.options}}
