"""The view database: which views of a moving board are kept."""

import numpy as np

from ibec3_ros.core.frames import frame_detection
from ibec3_ros.core.views import ViewDatabase, ViewOutcome

COLS, ROWS = 8, 6
WIDTH, HEIGHT = 346, 260


def board_at(x0: float, y0: float = 100.0, spacing_px: float = 10.0):
    """A fronto-parallel board's detection with its first corner at (x0, y0), pixels."""
    jj, ii = np.meshgrid(np.arange(COLS), np.arange(ROWS))
    corners = np.stack([x0 + spacing_px * jj, y0 + spacing_px * ii], -1).reshape(-1, 2)
    return frame_detection(corners.astype(float), COLS, ROWS)


def database(max_views: int) -> ViewDatabase:
    return ViewDatabase(COLS, ROWS, WIDTH, HEIGHT, min_distance=0.2, min_views=2,
                        ready_views=40, max_views=max_views)


def offer(db: ViewDatabase, x0: float, sharpness_px: float = 3.0) -> str:
    return db.offer(board_at(x0), sharpness_px=sharpness_px, t_ref_ns=int(x0),
                    window_index=int(x0))


def database_coverage_x(*xs: float) -> float:
    """The X bar of a database of boards at these x0, pixels."""
    db = database(max_views=len(xs))
    for x in xs:
        offer(db, x)
    return db.coverage().x


def test_a_full_database_makes_room_for_a_new_pose():
    """A board 70 px wide moves X by 1 / 287 per pixel: 10 and 80 are a pair 0.24 apart,
    200 is far from both, and 290 (X clipped at 1) is 0.28 from 200, farther than the
    pair's 0.24."""
    db = database(max_views=3)
    assert [offer(db, x) for x in (10, 80, 200)] == [ViewOutcome.added] * 3
    assert offer(db, 290) == ViewOutcome.replaced
    kept = sorted(v.window_index for v in db.views)
    assert len(kept) == 3 and 290 in kept and 200 in kept
    assert len({10, 80} & set(kept)) == 1      # one of the pair stays: its place is covered
    assert db.coverage().x > database_coverage_x(10, 200)


def test_a_full_database_keeps_its_poses_against_a_nearer_new_one():
    db = database(max_views=3)
    for x in (10, 80, 200):
        offer(db, x)
    # 0.21 from 200 (a new pose), but nearer than the closest kept pair (0.24): kept out;
    # as near and sharper than a kept view, it takes that one's place as before.
    assert offer(db, 261) == ViewOutcome.redundant
    assert offer(db, 203, sharpness_px=2.0) == ViewOutcome.replaced
    assert sorted(v.window_index for v in db.views) == [10, 80, 203]
