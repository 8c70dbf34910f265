// Scene rewards of a best-of-N batch in one submission: for every marker of every frame of
// every candidate (points laid out [N][S][M] as packed xyz), the penetration term
// ReLU(-sdf - margin) and its gradient, and for contact markers |sdf|; reduced per frame
// (sum of penetration, min |sdf| over contact markers with its argmin) by `frames`, then per
// candidate by `candidates`. CPU reference: runtime/src/gpu/reference.rs.

@group(0) @binding(0) var<storage, read> grid: array<f32>;
@group(0) @binding(1) var<storage, read> points: array<f32>;
// Per marker (M): 1 = contact marker, 0 = not.
@group(0) @binding(2) var<storage, read> contact_mask: array<u32>;
// Per point: xyz = d ReLU(-sdf - margin)/dp, w = sdf.
@group(0) @binding(3) var<storage, read_write> point_out: array<vec4<f32>>;
// Per frame [N][S]; contact gradient of the argmin marker in point_contact_grad.
@group(0) @binding(4) var<storage, read_write> frame_out: array<FrameReward>;
// Per candidate [N].
@group(0) @binding(5) var<storage, read_write> candidate_out: array<CandidateReward>;
// Per frame [N][S]: xyz = d min|sdf| / d p at the argmin marker, w = 0.
@group(0) @binding(6) var<storage, read_write> frame_contact_grad: array<vec4<f32>>;

var<immediate> params: RewardParams;

const WG: u32 = 64u;
const NONE: u32 = 0xffffffffu;

var<workgroup> wg_pene: array<f32, WG>;
var<workgroup> wg_cmin: array<f32, WG>;
var<workgroup> wg_carg: array<u32, WG>;
var<workgroup> wg_csdf: array<f32, WG>;
var<workgroup> wg_cgrad: array<vec3<f32>, WG>;

fn sample_grid(p: vec3<f32>) -> vec4<f32> {
    let dims = params.dims.xyz;
    let cell = trilinear_cell(p, params.origin_h.xyz, params.origin_h.w, dims);
    var c: array<f32, 8>;
    for (var k = 0u; k < 8u; k++) {
        let o = vec3<u32>(k & 1u, (k >> 1u) & 1u, (k >> 2u) & 1u);
        c[k] = grid[grid_index(min(cell.base + o, dims - vec3<u32>(1u)), dims)];
    }
    return trilinear_eval(c, cell.t, params.origin_h.w, cell.inside);
}

// Strictly better contact candidate: smaller |sdf|, ties to the smaller marker index.
fn better(a_val: f32, a_arg: u32, b_val: f32, b_arg: u32) -> bool {
    return a_arg != NONE && (b_arg == NONE || a_val < b_val || (a_val == b_val && a_arg < b_arg));
}

// One workgroup per frame: workgroup id x = frame s, y = candidate n.
@compute @workgroup_size(64)
fn frames(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let m_count = params.dims.w;
    let frame = wid.y * params.shape.x + wid.x;
    let margin = params.consts.x;
    var pene = 0.0;
    var cmin = 0.0;
    var carg = NONE;
    var csdf = 0.0;
    var cgrad = vec3<f32>(0.0);
    for (var m = lid; m < m_count; m += WG) {
        let i = frame * m_count + m;
        let p = vec3<f32>(points[3u * i], points[3u * i + 1u], points[3u * i + 2u]);
        let s = sample_grid(p);
        let sdf = s.x;
        let g = s.yzw;
        let x = -sdf - margin;
        var dp = vec3<f32>(0.0);
        if x > 0.0 {
            pene += x;
            dp = -g;
        }
        point_out[i] = vec4<f32>(dp, sdf);
        if contact_mask[m] != 0u {
            let a = abs(sdf);
            if better(a, m, cmin, carg) {
                cmin = a;
                carg = m;
                csdf = sdf;
                // d|sdf|/dp = sign(sdf) grad (sign(0) = +1).
                cgrad = select(g, -g, sdf < 0.0);
            }
        }
    }
    wg_pene[lid] = pene;
    wg_cmin[lid] = cmin;
    wg_carg[lid] = carg;
    wg_csdf[lid] = csdf;
    wg_cgrad[lid] = cgrad;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride >>= 1u) {
        if lid < stride {
            let o = lid + stride;
            wg_pene[lid] += wg_pene[o];
            if better(wg_cmin[o], wg_carg[o], wg_cmin[lid], wg_carg[lid]) {
                wg_cmin[lid] = wg_cmin[o];
                wg_carg[lid] = wg_carg[o];
                wg_csdf[lid] = wg_csdf[o];
                wg_cgrad[lid] = wg_cgrad[o];
            }
        }
        workgroupBarrier();
    }
    if lid == 0u {
        var r: FrameReward;
        let has = wg_carg[0] != NONE;
        r.sums = vec4<f32>(wg_pene[0], select(bitcast<f32>(0x7f800000u), wg_cmin[0], has), wg_csdf[0], 0.0);
        r.arg = vec4<u32>(wg_carg[0], 0u, 0u, 0u);
        frame_out[frame] = r;
        frame_contact_grad[frame] = vec4<f32>(wg_cgrad[0], 0.0);
    }
}

var<workgroup> wg_sum: array<vec4<f32>, WG>;

// One workgroup per candidate (workgroup id x = n), after `frames`.
@compute @workgroup_size(64)
fn candidates(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let s_count = params.shape.x;
    let eps = params.consts.y;
    var acc = vec4<f32>(0.0);
    for (var s = lid; s < s_count; s += WG) {
        let r = frame_out[wid.x * s_count + s];
        acc.x += r.sums.x;
        if r.arg.x != NONE {
            acc.y += max(r.sums.y - eps, 0.0);
            acc.w += 1.0;
        }
        acc.z = max(acc.z, r.sums.x);
    }
    wg_sum[lid] = acc;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride >>= 1u) {
        if lid < stride {
            let a = wg_sum[lid];
            let b = wg_sum[lid + stride];
            wg_sum[lid] = vec4<f32>(a.x + b.x, a.y + b.y, max(a.z, b.z), a.w + b.w);
        }
        workgroupBarrier();
    }
    if lid == 0u {
        candidate_out[wid.x].v = wg_sum[0];
    }
}
