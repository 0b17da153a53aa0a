# Shared helpers: validated config, design list, wildcard constraints.
import qdlib
from snakemake.exceptions import WorkflowError
from qdlib.config import ConfigError, resolve_path
from qdlib.config import validate as validate_config

try:
    validate_config(config)
except ConfigError as err:
    raise WorkflowError(f"invalid configuration:\n{err}") from None

DESIGNS = list(config["designs"])
QDLIB_VERSION = qdlib.__version__


wildcard_constraints:
    design="|".join(DESIGNS) if DESIGNS else "(?!)",


def design_files(wildcards):
    """The image and legend of an image design, so that editing them reruns the design."""
    spec = config["designs"][wildcards.design]
    if spec["kind"] != "image":
        return {}
    return {
        "image": str(resolve_path(spec["image"])),
        "legend": str(resolve_path(spec["legend"])),
    }
