#version 430 core
// G-buffer pass, fragment stage: view-space position and normal, and the material id (the
// procedural albedo of material.glsl is evaluated later, once per pixel, in lighting.frag).
in vec3 v_view_pos;
in vec3 v_view_normal;
flat in int v_material;

layout(location = 0) out vec4 g_position;  // view-space xyz, w = 1 where there is geometry
layout(location = 1) out vec4 g_normal;    // xyz: view-space unit normal, w: material id

void main() {
    vec3 n = normalize(v_view_normal);
    if (!gl_FrontFacing) n = -n;  // two-sided surfaces
    g_position = vec4(v_view_pos, 1.0);
    g_normal = vec4(n, float(v_material));
}
