"""The Push-CNN in one package: what the ranker needs at run time, and what makes and judges its
data and weights offline. Nothing here is imported on ``import shared.push_cnn``: torch loads only
with ``network`` or ``training``.

- ``input``: the push-centric 64 x 64 input of a proposal (encoding version, the frame's scene image).
- ``network``: the paper's network (``push-cnn-1``), shipped weights by name, their manifests.
- ``clearance``: the free space ahead of a push, which vetoes blocked proposals.
- ``labels``: the paper's four criteria of a good push, from the object poses before and after.
- ``dense``: a collection's files, the data set manifest and hash, dense (every proposal) loading.
- ``training``: ``singulate train``'s loop, data loading and figures.
- ``validation``: held-out figures of weights on dense data (AP, top-1, reliability).

The drivers live elsewhere: ``singulate collect`` (the stack and the privileged labeller make the
data), ``singulate train`` and ``singulate dataset`` (the command line), the ``cnn`` ranker
(``services/ranker/rankers.py``).
"""
