"""Store operations: bundle import and export, session assembly, step-by-step edits.

A session is turned into a ``chaincal-bundle/1`` document by :func:`assemble_bundle` (rows plus
the names of the image blobs); :func:`import_bundle` does the inverse in one transaction after
every check has passed, so a refused bundle leaves nothing behind. The step-by-step functions
validate first (read transaction), do slow work (decoding, detection) outside any transaction,
and write in one short transaction.

Split by aggregate (common, assemble, transfer, sessions, inputs, results, studies); every
name is re-exported here, so callers keep importing ``from .store import X``.
"""

from .common import (  # noqa: F401
    add_reading,
    camera_row,
    canonical_json,
    check_filename,
    ensure_editable,
    fingerprint,
    get_or_404,
    is_finalised,
    latest_by_name,
    load_session,
    load_session_for_write,
    load_sessions,
    naive_utc,
    object_frozen,
    object_plates,
    plate_row,
    robot_row,
    same_camera,
    session_cameras,
    store_image,
    stored_item,
    to_mm,
)
from .assemble import (  # noqa: F401
    assemble_bundle,
    bundle_of,
    completeness,
)
from .transfer import (  # noqa: F401
    check_zip,
    export_bundle,
    import_bundle,
    read_bundle_zip,
    write_bundle_zip,
)
from .sessions import (  # noqa: F401
    add_camera,
    create_session,
    finalise_session,
    revise_session,
    update_session,
)
from .inputs import (  # noqa: F401
    add_capture,
    add_chain_link,
    add_heading_reading,
    add_shot,
    add_stereo_image,
    add_tracker_nests,
    delete_capture,
    delete_chain_link,
    delete_shot,
    delete_stereo_image,
    delete_tracker_nest,
    patch_capture,
    patch_shot,
    prepare_capture,
    prepare_chain_link,
    prepare_stereo_image,
    replaced_link,
    set_nest_stereo,
    set_nests,
    set_reference_point,
    software,
    upload_image,
)
from .results import (  # noqa: F401
    ResultContext,
    add_result,
    image_source,
    latest_result_id,
    latest_result_ids,
    result_context,
)
from .studies import (  # noqa: F401
    create_study,
    delete_study,
    list_studies,
    study_inputs,
)
from .summaries import (  # noqa: F401
    fill_summaries,
    inputs_complete,
    refresh_sessions,
)
