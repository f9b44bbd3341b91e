"""Serving a policy and its adaptive horizon over the network (issue I): ``wire`` (msgpack with
explicit arrays), ``protocol`` (the messages), ``server`` (``sahorizon serve``), ``client`` (the
robot side, torch-free) and ``remote`` (a served policy as a local ChunkPolicy + horizon rule).
Nothing is imported here, so ``import sahorizon.serving.client`` pulls in no torch."""
