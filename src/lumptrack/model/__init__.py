"""Robot models: the registry and loader, URDF validation, the paper's RR arm.

Also the configuration-space arithmetic of continuous joints (:mod:`lumptrack.model.configuration`)
and the physical checks of a description (:mod:`lumptrack.model.validation`).
"""
