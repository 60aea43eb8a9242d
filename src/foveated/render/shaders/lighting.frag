#version 430 core
// Deferred shading: Lambert + Blinn-Phong point lights with inverse-square falloff and a
// hemispherical ambient term. With WITH_AO the ambient term is scaled by the ambient occlusion
// and the direct light by mix(1, ao, AO_DIRECT) (AO as a cheap contact-shadow term).
// Output: linear RGB relative to the display's peak white.
//
// With FOVEA_BLEND (the foveal inset of foveated resolution) the pass draws the window's polygon
// (inset.vert) straight into the target image over the upsampled periphery: the G-buffer texel
// of target pixel g is g - u_gbuffer_origin, the output alpha is the foveation layout's weight
// (GL blending src_alpha / one_minus_src_alpha does the radial blend). Where the weight is 1 the
// blend writes the shaded value unchanged, where it is 0 (the polygon's slivers outside the
// circle) it keeps the periphery unchanged. No discard: on llvmpipe a shader that may discard
// cost 2-3 ms more over the 1080p window than the shading it saved.
#include "material.glsl"
#ifdef FOVEA_BLEND
#include "foveation.glsl"
#endif

#ifndef AO_DIRECT
#define AO_DIRECT 0.5
#endif
#ifndef NUM_LIGHTS
#define NUM_LIGHTS 8
#endif

uniform sampler2D u_position;
uniform sampler2D u_normal;      // xyz: normal, w: material id (gbuffer.frag)
uniform mat4 u_view_inv;          // view -> world
#ifdef WITH_AO
uniform sampler2D u_ao;
#endif
uniform vec3 u_light_pos[NUM_LIGHTS];    // view space, m
uniform vec3 u_light_color[NUM_LIGHTS];  // linear intensity
uniform vec3 u_sky_up;                   // view-space world-up direction
uniform vec3 u_ambient_sky;
uniform vec3 u_ambient_ground;
uniform vec3 u_background;

#ifdef FOVEA_BLEND
uniform ivec2 u_gbuffer_origin;  // GL pixel coordinates of G-buffer texel (0, 0) in the target
uniform vec2 u_size;             // target W, H
uniform vec2 u_fixation;         // px, x = column, y = row from the top
uniform float u_radius_px;
uniform float u_border_px;
#endif

out vec4 f_color;

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    float alpha = 1.0;
#ifdef FOVEA_BLEND
    vec2 p = vec2(gl_FragCoord.x - 0.5, u_size.y - gl_FragCoord.y - 0.5);
    alpha = foveation_weight(distance(p, u_fixation), u_radius_px, u_border_px);
    px -= u_gbuffer_origin;
#endif
    vec4 P = texelFetch(u_position, px, 0);
    if (P.w < 0.5) {
        f_color = vec4(u_background, alpha);
        return;
    }
    vec4 NM = texelFetch(u_normal, px, 0);
    vec3 N = NM.xyz;
    int material = int(NM.w + 0.5);
    vec3 A = albedo(material, (u_view_inv * vec4(P.xyz, 1.0)).xyz, mat3(u_view_inv) * N);
    vec3 V = normalize(-P.xyz);
    float ao = 1.0;
#ifdef WITH_AO
    ao = texelFetch(u_ao, px, 0).r;
#endif
    float h = 0.5 + 0.5 * dot(N, u_sky_up);
    vec3 ambient = A * mix(u_ambient_ground, u_ambient_sky, h) * ao;
    vec3 diffuse = vec3(0.0), specular = vec3(0.0);
    for (int i = 0; i < NUM_LIGHTS; ++i) {
        vec3 Lv = u_light_pos[i] - P.xyz;
        float d2 = dot(Lv, Lv);
        vec3 L = Lv * inversesqrt(d2);
        float ndl = max(dot(N, L), 0.0);
        vec3 H = normalize(L + V);
        // Blinn-Phong (n.h)^32 by five squarings: llvmpipe's pow is exp2(32 log2 x), two
        // polynomial approximations per light; the squarings differ from it by <= 1.2e-7 in the output
        float nh = max(dot(N, H), 0.0);
        nh *= nh; nh *= nh; nh *= nh; nh *= nh; nh *= nh;
        float spec = nh * 0.15;
        // one division per light, and the albedo applied once after the loop:
        // sum_i (A ndl + spec ndl) c_i / (1 + d2) = A sum_i E_i + sum_i spec E_i
        vec3 E = u_light_color[i] * (ndl / (1.0 + d2));  // irradiance, inverse-square falloff
        diffuse += E;
        specular += spec * E;
    }
    vec3 color = A * diffuse + specular;
    f_color = vec4(ambient + color * mix(1.0, ao, AO_DIRECT), alpha);
}
