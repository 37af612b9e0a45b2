"""The interfaced-Lambertian (IL) microfacet model: specular and body terms."""
from ._model import DEFAULT_BODY_SAMPLES as DEFAULT_BODY_SAMPLES
from ._model import GAF_OPTIONS as GAF_OPTIONS
from ._model import InterfacedLambertian as InterfacedLambertian
from ._model import body_rule as body_rule
from ._model import fibonacci_nodes as fibonacci_nodes
from ._model import flat_body as flat_body

__all__ = ["InterfacedLambertian", "GAF_OPTIONS", "DEFAULT_BODY_SAMPLES", "flat_body",
           "body_rule", "fibonacci_nodes"]
