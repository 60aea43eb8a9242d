#version 430 core
// Procedural materials of the cathedral (stone blocks, a marble chequer, wood grain, bunnies,
// a user's mesh): linear reflectance from the material id, world position (m) and world normal.
// Evaluated once per pixel in the deferred lighting pass, not per fragment in the G-buffer pass,
// so overdraw does not multiply its cost.

float hash13(vec3 p) {
    p = fract(p * 0.1031);
    p += dot(p, p.zyx + 31.32);
    return fract((p.x + p.y) * p.z);
}

float value_noise(vec3 p) {
    vec3 i = floor(p);
    vec3 f = fract(p);
    vec3 u = f * f * (3.0 - 2.0 * f);
    float n000 = hash13(i), n100 = hash13(i + vec3(1, 0, 0));
    float n010 = hash13(i + vec3(0, 1, 0)), n110 = hash13(i + vec3(1, 1, 0));
    float n001 = hash13(i + vec3(0, 0, 1)), n101 = hash13(i + vec3(1, 0, 1));
    float n011 = hash13(i + vec3(0, 1, 1)), n111 = hash13(i + vec3(1, 1, 1));
    return mix(mix(mix(n000, n100, u.x), mix(n010, n110, u.x), u.y),
               mix(mix(n001, n101, u.x), mix(n011, n111, u.x), u.y), u.z);
}

float fbm(vec3 p) {
    float s = 0.0, a = 0.5;
    for (int i = 0; i < 4; ++i) {
        s += a * value_noise(p);
        p *= 2.03;
        a *= 0.5;
    }
    return s;
}

vec3 albedo(int material, vec3 w, vec3 n) {
    // One fbm per pixel: wood's grain runs along x, every other material's is isotropic. The
    // argument is selected, not the result: llvmpipe runs both sides of a branch for a whole
    // 4x4 block, so two fbm calls (one per side) cost twice one call with a selected argument.
    float grain = fbm(material == 2 ? vec3(w.x * 0.5, w.y * 30.0, w.z * 30.0) : w * 4.0);
    if (material == 0) {  // stone: blocks 0.6 x 0.3 m with darker joints
        vec2 uv = abs(n.y) > 0.7 ? w.xz : (abs(n.x) > abs(n.z) ? w.zy : w.xy);
        vec2 b = vec2(uv.x / 0.6 + 0.5 * floor(uv.y / 0.3), uv.y / 0.3);
        vec2 e = min(fract(b), 1.0 - fract(b));
        float joint = smoothstep(0.0, 0.06, min(e.x, e.y));
        float block = 0.85 + 0.3 * hash13(vec3(floor(b), 7.0));
        return vec3(0.62, 0.57, 0.49) * block * (0.6 + 0.4 * joint) * (0.8 + 0.4 * grain);
    }
    if (material == 1) {  // floor: 1 m marble chequer
        float c = mod(floor(w.x) + floor(w.z), 2.0);
        return mix(vec3(0.55, 0.52, 0.47), vec3(0.2, 0.19, 0.18), c) * (0.85 + 0.3 * grain);
    }
    if (material == 2) {  // wood: grain along x
        return vec3(0.36, 0.2, 0.1) * (0.7 + 0.6 * grain);
    }
    if (material == 3) {  // bunnies: pale clay
        return vec3(0.78, 0.76, 0.72) * (0.9 + 0.2 * grain);
    }
    return vec3(0.7, 0.7, 0.7) * (0.9 + 0.2 * grain);  // a user's mesh
}
