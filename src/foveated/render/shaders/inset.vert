#version 430 core
// Foveated resolution, foveal inset: a regular N-gon circumscribing the circle of radius
// u_radius_px about the fixation, as N triangles from gl_VertexID (no vertex buffer; draw 3 N
// vertices). Drawn instead of a full-viewport triangle over the bounding rectangle so that the
// rasteriser never generates the rectangle's corners outside the window (27 % more than the
// circle; a 16-gon has 1.3 % more, and few enough inner edges: llvmpipe shades a 4x4 block once
// per triangle touching it). Each corner is computed by the same expression in the two
// triangles that share it, so the fan is watertight. z = 1: depth 1 (the far plane) where the
// mask pass draws it.
#ifndef SIDES
#define SIDES 16
#endif

uniform vec2 u_centre;     // the fixation in the target's GL window coordinates (x right, y up, pixel edges)
uniform vec2 u_origin;     // the target pixel at the viewport's lower-left corner (GL window coordinates)
uniform vec2 u_extent;     // the viewport's width and height, px
uniform float u_radius_px; // the circle the polygon circumscribes (its apothem)

void main() {
    int t = gl_VertexID / 3;
    int k = gl_VertexID - 3 * t;
    vec2 p = u_centre;
    if (k > 0) {
        float a = 6.28318530718 * float((t + k - 1) % SIDES) / float(SIDES);
        p += u_radius_px / cos(3.14159265359 / float(SIDES)) * vec2(cos(a), sin(a));
    }
    gl_Position = vec4((p - u_origin) / u_extent * 2.0 - 1.0, 1.0, 1.0);
}
