"""The web page: the viser server, the shared scene, one panel per viewer, who may steer, exports."""
