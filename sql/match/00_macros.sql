-- matches, macros: the expressions every step of the join shares, defined once.
-- bin_of: the side bin of a length (u: the log-width of a bin, matches.bins_per_range bins
-- per tolerance range). bin_from / bin_to: the first and last bin a side's match range
-- [s (1 - tol), s (1 + tol)] reaches, widened by 1e-9 of a bin so rounding only adds bins.
-- axis_cos: |cos| of the angle between two clamp axes (lines: a sign is meaningless).
-- polar_gap: a lower bound of the angle (deg) between any axis whose polar angle lies in
-- lo_a..hi_a and any whose polar angle lies in lo_b..hi_b (polar angles in 0..90, an axis
-- flipped to z >= 0): the angle between two lines is at least min(|p - p'|, 180 - p - p').
-- axes_within: for each of the three clamps the two polar ranges can hold axes inside
-- the cone of each other (false proves that no grasp of the one range matches one of the other).
-- grasp_match: the exact hyper-rectangle rule of JoinCGS, member m against reference r:
-- every side within +-tol of the reference's, every axis inside the friction cone.
-- further_match: the same rule on the further contacts of an n >= 4 clamp grasp (list
-- columns, null for n = 3): every further distance within +-tol, every further axis inside
-- the cone, and no further contact on the opposite side of the reference plane
-- (chirality -1 against +1, where 0 is a contact within tolerance of the plane).
-- sides_within: the three sides of member m each within +-tol of the reference's (part of grasp_match).
-- further_near: the first three further distances (scalar columns further_dist_0..2, null for
-- n = 3) each within +-tol of the reference's, the same comparison further_match makes on
-- them, so it is implied by the exact test: a cheap filter before it (on brackets3 at 4 clamps
-- 183k of the 75M pairs whose three sides match pass it). near_match: both, the scalar filter
-- the hits apply before the exact test (13_hits, cell_hits).
-- further_error / further_cos: the worst further distance error and axis |cos| (0 and 1
-- when there is none).
-- exact_match: the whole exact test of member m against reference r (grasp_match, further_match and
-- position_ok): the one test every step that proves a match uses. A case, not an and: DuckDB may
-- evaluate the terms of an and in any order, and position_ok, costly, must see only the pairs
-- that pass the others (brackets3 at 15 mm: 9.7M pairs through position_error as an and, 8.5k as a case).
-- position_ok: the contacts' position error (position_error, a function the Python layer
-- registers: the largest contact distance after the best rigid alignment, mm) within
-- pos_tol, always true when pos_tol is 0 (matches.position_tolerance_mm off), and then
-- position_error is never called. Two contacts each within e of their partners are at a
-- distance within 2 e of theirs, so a side more than 2 pos_tol off fails first (a scalar).
-- For 3 clamps position_ok needs no function: the three sides fix each triangle in its
-- plane (contact 0 at the origin, 1 at (side_2, 0), 2 at (tri_x, tri_y) above the x axis),
-- and the best rigid motion of one coplanar triangle onto another keeps the plane: it is
-- the best turn of the centred member onto the centred reference in that plane, of the
-- member as it is or mirrored (y -> -y), whichever leaves the smaller sum of squares
-- (2-D Procrustes: the turn's cosine and sine are tri_dot and -tri_cross over tri_turn, the
-- centred sums of dot and cross products and their norm). tri_plane_e2 is the largest
-- squared contact error after it (tri_e2: one contact's, from the centred coordinates
-- tri_cx_k, tri_cy_k). Contact 2's coordinates are columns of members, refs and lists,
-- plane_x and plane_y (null for n >= 4 and with the tolerance off), computed once per row:
-- as macro arguments they would be recomputed at every use.
-- range_low / range_high: a side's match range, [s (1 - tol), s (1 + tol)], narrowed to
-- s -+ 2 pos_tol when the position tolerance is on and tighter.
-- ordered_share: the share (0..1) of a sub-cell's members no worse than core_top, as if
-- their member_order were spread evenly over top_order..last_order. bin_share: the share
-- (0..1) of side bin k (ln side in [k u, (k + 1) u]) inside low..high, as if its members were
-- spread evenly over ln side (both for the lists' size estimate).
create or replace temp macro bin_of(side, u) as cast(floor(ln(side) / u) as integer);
create or replace temp macro bin_from(side, tol, u) as cast(floor(ln(side * (1 - tol)) / u - 1e-9) as integer);
create or replace temp macro bin_to(side, tol, u) as cast(floor(ln(side * (1 + tol)) / u + 1e-9) as integer);
create or replace temp macro axis_cos(polar_a, azimuth_a, polar_b, azimuth_b) as
    abs(sin(radians(polar_a)) * sin(radians(polar_b)) * cos(radians(azimuth_a - azimuth_b))
        + cos(radians(polar_a)) * cos(radians(polar_b)));
create or replace temp macro polar_gap(lo_a, hi_a, lo_b, hi_b) as
    least(greatest(lo_a - hi_b, lo_b - hi_a, 0.0), 180.0 - hi_a - hi_b);
create or replace temp macro axes_within(
        a_lo_0, a_hi_0, a_lo_1, a_hi_1, a_lo_2, a_hi_2,
        b_lo_0, b_hi_0, b_lo_1, b_hi_1, b_lo_2, b_hi_2, cone_deg) as
    polar_gap(a_lo_0, a_hi_0, b_lo_0, b_hi_0) <= cone_deg
    and polar_gap(a_lo_1, a_hi_1, b_lo_1, b_hi_1) <= cone_deg
    and polar_gap(a_lo_2, a_hi_2, b_lo_2, b_hi_2) <= cone_deg;
create or replace temp macro sides_within(r_side_0, r_side_1, r_side_2, m_side_0, m_side_1, m_side_2, tol) as
    abs(m_side_0 - r_side_0) <= tol * r_side_0
    and abs(m_side_1 - r_side_1) <= tol * r_side_1
    and abs(m_side_2 - r_side_2) <= tol * r_side_2;
create or replace temp macro grasp_match(
        r_side_0, r_side_1, r_side_2, r_polar_0, r_azimuth_0, r_polar_1, r_azimuth_1, r_polar_2, r_azimuth_2,
        m_side_0, m_side_1, m_side_2, m_polar_0, m_azimuth_0, m_polar_1, m_azimuth_1, m_polar_2, m_azimuth_2,
        tol, cos_cone) as
    sides_within(r_side_0, r_side_1, r_side_2, m_side_0, m_side_1, m_side_2, tol)
    and axis_cos(r_polar_0, r_azimuth_0, m_polar_0, m_azimuth_0) >= cos_cone
    and axis_cos(r_polar_1, r_azimuth_1, m_polar_1, m_azimuth_1) >= cos_cone
    and axis_cos(r_polar_2, r_azimuth_2, m_polar_2, m_azimuth_2) >= cos_cone;
create or replace temp macro further_match(
        r_dist, r_chirality, r_polar, r_azimuth, m_dist, m_chirality, m_polar, m_azimuth, tol, cos_cone) as
    r_dist is null
    or (list_bool_and(list_transform(range(1, len(r_dist) + 1),
                                     lambda e: abs(m_dist[e] - r_dist[e]) <= tol * r_dist[e]))
        and list_bool_and(list_transform(range(1, len(r_polar) + 1),
                                         lambda k: axis_cos(r_polar[k], r_azimuth[k], m_polar[k], m_azimuth[k]) >= cos_cone
                                                   and r_chirality[k] * m_chirality[k] >= 0)));
create or replace temp macro further_near(r_0, r_1, r_2, m_0, m_1, m_2, tol) as
    r_0 is null
    or (abs(m_0 - r_0) <= tol * r_0 and abs(m_1 - r_1) <= tol * r_1 and abs(m_2 - r_2) <= tol * r_2);
create or replace temp macro near_match(
        r_side_0, r_side_1, r_side_2, r_0, r_1, r_2, m_side_0, m_side_1, m_side_2, m_0, m_1, m_2, tol) as
    sides_within(r_side_0, r_side_1, r_side_2, m_side_0, m_side_1, m_side_2, tol)
    and further_near(r_0, r_1, r_2, m_0, m_1, m_2, tol);
create or replace temp macro further_error(r_dist, m_dist) as
    coalesce(list_max(list_transform(range(1, len(r_dist) + 1),
                                     lambda e: abs(m_dist[e] - r_dist[e]) / r_dist[e])), 0.0);
create or replace temp macro further_cos(r_polar, r_azimuth, m_polar, m_azimuth) as
    coalesce(list_min(list_transform(range(1, len(r_polar) + 1),
                                     lambda k: axis_cos(r_polar[k], r_azimuth[k], m_polar[k], m_azimuth[k]))), 1.0);
create or replace temp macro tri_x(s0, s1, s2) as (s2 * s2 + s1 * s1 - s0 * s0) / (2 * s2);
create or replace temp macro tri_y(s0, s1, s2) as sqrt(greatest(s1 * s1 - tri_x(s0, s1, s2) ^ 2, 0.0));
create or replace temp macro tri_dot(p2, px, py, q2, qx, qy) as
    p2 * q2 + px * qx + py * qy - ((p2 + px) * (q2 + qx) + py * qy) / 3;
create or replace temp macro tri_cross(p2, px, py, q2, qx, qy) as
    px * qy - py * qx - ((p2 + px) * qy - py * (q2 + qx)) / 3;
create or replace temp macro tri_turn(p2, px, py, q2, qx, qy) as
    sqrt(tri_dot(p2, px, py, q2, qx, qy) ^ 2 + tri_cross(p2, px, py, q2, qx, qy) ^ 2);
create or replace temp macro tri_cx_0(p2, px) as -(p2 + px) / 3;
create or replace temp macro tri_cx_1(p2, px) as (2 * p2 - px) / 3;
create or replace temp macro tri_cx_2(p2, px) as (2 * px - p2) / 3;
create or replace temp macro tri_cy_01(py) as -py / 3;
create or replace temp macro tri_cy_2(py) as 2 * py / 3;
create or replace temp macro tri_e2(ux, uy, vx, vy, d, c, rho) as
    ux * ux + uy * uy + vx * vx + vy * vy - 2 * (d * (ux * vx + uy * vy) + c * (ux * vy - uy * vx)) / rho;
create or replace temp macro tri_fit_e2(p2, px, py, q2, qx, qy) as
    greatest(tri_e2(tri_cx_0(p2, px), tri_cy_01(py), tri_cx_0(q2, qx), tri_cy_01(qy),
                    tri_dot(p2, px, py, q2, qx, qy), tri_cross(p2, px, py, q2, qx, qy), tri_turn(p2, px, py, q2, qx, qy)),
             tri_e2(tri_cx_1(p2, px), tri_cy_01(py), tri_cx_1(q2, qx), tri_cy_01(qy),
                    tri_dot(p2, px, py, q2, qx, qy), tri_cross(p2, px, py, q2, qx, qy), tri_turn(p2, px, py, q2, qx, qy)),
             tri_e2(tri_cx_2(p2, px), tri_cy_2(py), tri_cx_2(q2, qx), tri_cy_2(qy),
                    tri_dot(p2, px, py, q2, qx, qy), tri_cross(p2, px, py, q2, qx, qy), tri_turn(p2, px, py, q2, qx, qy)));
create or replace temp macro tri_plane_e2(p2, px, py, q2, qx, qy) as
    case when tri_turn(p2, px, py, q2, qx, qy) >= tri_turn(p2, px, py, q2, qx, -qy)
         then tri_fit_e2(p2, px, py, q2, qx, qy)
         else tri_fit_e2(p2, px, py, q2, qx, -qy) end;
create or replace temp macro plane_x(side_0, side_1, side_2, further_dist, pos_tol) as
    case when pos_tol > 0 and further_dist is null then tri_x(side_0, side_1, side_2) end;
create or replace temp macro plane_y(side_0, side_1, side_2, further_dist, pos_tol) as
    case when pos_tol > 0 and further_dist is null then tri_y(side_0, side_1, side_2) end;
create or replace temp macro position_ok(
        r_side_0, r_side_1, r_side_2, r_dist, r_height, r_plane_x, r_plane_y,
        m_side_0, m_side_1, m_side_2, m_dist, m_height, m_plane_x, m_plane_y, pos_tol) as
    case when pos_tol <= 0 then true
         when abs(m_side_0 - r_side_0) > 2 * pos_tol or abs(m_side_1 - r_side_1) > 2 * pos_tol
              or abs(m_side_2 - r_side_2) > 2 * pos_tol then false
         when r_dist is null
         then tri_plane_e2(r_side_2, r_plane_x, r_plane_y, m_side_2, m_plane_x, m_plane_y) <= pos_tol * pos_tol
         else position_error(r_side_0, r_side_1, r_side_2, r_dist, r_height,
                             m_side_0, m_side_1, m_side_2, m_dist, m_height) <= pos_tol end;
create or replace temp macro range_low(side, tol, pos_tol) as
    case when pos_tol > 0 then greatest(side * (1 - tol), side - 2 * pos_tol) else side * (1 - tol) end;
create or replace temp macro range_high(side, tol, pos_tol) as
    case when pos_tol > 0 then least(side * (1 + tol), side + 2 * pos_tol) else side * (1 + tol) end;
create or replace temp macro exact_match(
        r_side_0, r_side_1, r_side_2, r_polar_0, r_azimuth_0, r_polar_1, r_azimuth_1, r_polar_2, r_azimuth_2,
        r_dist, r_chirality, r_polar, r_azimuth, r_height, r_plane_x, r_plane_y,
        m_side_0, m_side_1, m_side_2, m_polar_0, m_azimuth_0, m_polar_1, m_azimuth_1, m_polar_2, m_azimuth_2,
        m_dist, m_chirality, m_polar, m_azimuth, m_height, m_plane_x, m_plane_y,
        tol, cos_cone, pos_tol) as
    case when grasp_match(r_side_0, r_side_1, r_side_2, r_polar_0, r_azimuth_0, r_polar_1, r_azimuth_1,
                          r_polar_2, r_azimuth_2, m_side_0, m_side_1, m_side_2, m_polar_0, m_azimuth_0,
                          m_polar_1, m_azimuth_1, m_polar_2, m_azimuth_2, tol, cos_cone)
              and further_match(r_dist, r_chirality, r_polar, r_azimuth, m_dist, m_chirality, m_polar, m_azimuth,
                                tol, cos_cone)
         then position_ok(r_side_0, r_side_1, r_side_2, r_dist, r_height, r_plane_x, r_plane_y,
                          m_side_0, m_side_1, m_side_2, m_dist, m_height, m_plane_x, m_plane_y, pos_tol)
         else false end;
-- distance_key: a grasp's C(n, 2) contact distances sorted, largest first: the same for
-- every labelling of its contacts (n >= 4 clamps, sql/match/distance_key/).
create or replace temp macro distance_key(side_0, side_1, side_2, further_dist) as
    list_sort(list_concat([side_0, side_1, side_2], further_dist), 'DESC');
-- tilt_of: the bin (width w degrees) of a polar angle (n >= 4 clamps' contact cells).
-- tilt_from / tilt_to: the first and last bin holding a polar angle p' whose axis can lie
-- within the cone (half-angle cone_deg) of an axis at polar angle p: |p - p'| <= cone_deg,
-- or p + p' >= 180 - cone_deg (both axes near the plane), possible only for p >= 90 - cone_deg.
create or replace temp macro tilt_of(polar, w) as cast(floor(polar / w) as integer);
create or replace temp macro tilt_from(polar, cone_deg, w) as tilt_of(greatest(polar - cone_deg, 0.0), w);
create or replace temp macro tilt_to(polar, cone_deg, w) as
    tilt_of(case when polar >= 90.0 - cone_deg then 90.0 else least(polar + cone_deg, 90.0) end, w);
create or replace temp macro ordered_share(core_top, top_order, last_order) as
    least(1.0, greatest(0.0, (core_top - top_order + 1.0) / (last_order - top_order + 1.0)));
create or replace temp macro bin_share(low, high, k, u) as
    greatest(0.0, least(ln(high), (k + 1) * u) - greatest(ln(low), k * u)) / u;
