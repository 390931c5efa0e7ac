"""The skinning codec (the default, registered as ``dynsurf``): affine bones, a linear latent.

`codec.py` is the codec; `decompose.py` fits the skin, `linear.py` the latent and its stored
decoder, `mapped.py` its passes over frame chunks, `kernel.py` the compiled decoder. The bone
blend (`codec/bone_blend.py`) and the sparse corrective (`codec/corrective.py`) sit one level
up because the decoder structure that exporters read (`codec/structure.py`) carries them too.
"""
