"""twopoint.models.lanecost: the lane cost-map encoder-decoder (docs/lanecost.md).

``model`` (the network, no Lightning), ``features`` (near/far points of a cost map), ``data``
(autolabel runs -> tensors), ``module`` (the LightningModule), ``plots`` (the evaluation PNG).
"""
