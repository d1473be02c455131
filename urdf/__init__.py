"""Robot and scene models (URDF) of ptm-drake: the Drake package ``ptm_drake_models``.

Data only; installed as the Python package ``ptm_drake_models`` so that
``ptm_drake.systems.robot.PACKAGE_XML`` finds ``package.xml`` outside a checkout.
"""
