#version 430 core
// Foveated terrain tessellation, fragment stage: the colour the evaluation stage lit per
// generated vertex (terrain.tese), interpolated across the triangle; linear values relative
// to the display's peak white (1.0 = peak).
// #define WIREFRAME: flat line colour by tile level (blue = low, red = reference), the paper's Fig. 4.
//
// Per-vertex (Gouraud) lighting keeps the per-pixel work, which the tessellation level does
// not control, to one interpolated colour: on a software rasteriser the per-fragment lighting
// was the bulk of the frame's fixed cost (docs/render-terrain-raycast.md, "Profile").

#ifdef WIREFRAME
flat in float e_level;
uniform vec2 u_level_range;  // (peripheral, reference) level
#else
in vec3 e_color;
#endif

out vec4 frag_color;

void main() {
#ifdef WIREFRAME
    float t = clamp((e_level - u_level_range.x) / max(u_level_range.y - u_level_range.x, 1.0), 0.0, 1.0);
    frag_color = vec4(mix(vec3(0.15, 0.35, 1.0), vec3(1.0, 0.25, 0.1), t), 1.0);
#else
    frag_color = vec4(e_color, 1.0);
#endif
}
