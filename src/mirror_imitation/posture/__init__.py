"""What the robot feels: the posture codec (the frozen VAE's H and G), the babbling dataset, VAE training.

:class:`~mirror_imitation.posture.codec.PostureCodec` runs the VAE with
onnxruntime; :mod:`~mirror_imitation.posture.babbling` builds the postures
it is trained on; :mod:`~mirror_imitation.posture.vae` trains it with torch
(the ``train`` extra).
"""
