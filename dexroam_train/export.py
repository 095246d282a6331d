"""`python -m dexroam_train.export <checkpoint> <out>`: kept as the entry point; the code lives in
`dexroam_train.deploy` (export in `deploy.export`, loading in `deploy.runtime`)."""

from dexroam_train.deploy.export import (  # noqa: F401  (the public names this module always had)
    ExportSummary,
    export_bundle,
    find_pretrained_dir,
    find_train_config,
    main,
    make_self_contained,
    resolve_action_mode,
)
from dexroam_train.deploy.manifest import (  # noqa: F401
    BUNDLE_FORMAT,
    BUNDLE_VERSION,
    BundleError,
    verify_manifest,
    write_manifest,
)
from dexroam_train.deploy.model_card import model_card  # noqa: F401
from dexroam_train.deploy.runtime import (  # noqa: F401
    INFERENCE_DTYPES,
    BundlePolicy,
    DeployedPolicy,
    load_bundle,
    load_policy,
)

if __name__ == "__main__":
    main()
