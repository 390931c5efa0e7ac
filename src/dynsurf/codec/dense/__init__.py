"""The paper's dense autoencoders (VAE ``paper``, plain ``ae``) and their torch training loop.

`network.py` is the shared codec; `paper.py`/`ae.py` register the two variants; `torch_fit.py`
is the training loop every torch codec shares and `ddp.py` its data-parallel group (torchrun).
"""
