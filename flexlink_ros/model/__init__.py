"""Models of the testbed: the flexible link of eq. 3 and the second-order closed loop."""
from .flexible import (FlexibleLinkModel, LinkIntegrals, foreshortening, link_integrals,
                       link_integrals_quadrature, phi)
from .second_order import SecondOrderModel

__all__ = ["FlexibleLinkModel", "LinkIntegrals", "SecondOrderModel", "foreshortening",
           "link_integrals", "link_integrals_quadrature", "phi"]
