#version 430 core
// Foveated terrain tessellation, evaluation stage: displace each generated vertex by the
// heightfield (bilinear between samples), give it a normal and a material colour from the
// heightfield at that point and light it there (sun + sky, aerial perspective), so that a
// coarser tessellation also shades coarser and the per-pixel work stays one interpolated
// colour (Gouraud shading; terrain.frag).
// #define WIREFRAME: pass the tile's level instead of a colour (the paper's Fig. 4).
//
// Equal spacing: with integer levels both tiles of a shared edge place its vertices at
// the same parameters k/n, and the grid position origin + (u, v) is exact in float.
//
// Winding: u runs along +x and v along +z, so a triangle counter-clockwise in (u, v) is
// clockwise seen from above (+y); `cw` makes the upper side the front face, and the
// renderer culls back faces (slopes facing away from the camera are never visible).

layout(quads, equal_spacing, cw) in;

patch in vec2 p_origin;
patch in float p_level;

uniform sampler2D u_height;   // R32F, metres, texel (col, row) = sample (col, row)
uniform vec2 u_tiles;         // tiles along x (columns) and z (rows)
uniform vec2 u_extent_m;      // terrain size along x and z in metres
uniform vec2 u_height_range;  // min, max height in metres
uniform mat4 u_view_proj;
uniform vec3 u_eye;
uniform vec3 u_sun_dir;      // towards the sun, unit length
uniform vec3 u_sky;          // sky colour (also the fog colour)
uniform float u_fog_density; // per metre

#ifdef WIREFRAME
flat out float e_level;
#else
out vec3 e_color;
#endif

float height_at(vec2 uv) {
    vec2 n = vec2(textureSize(u_height, 0));
    return texture(u_height, (uv * (n - 1.0) + 0.5) / n).r;  // sample centres at uv = k / (n - 1)
}

void main() {
    vec2 grid = p_origin + gl_TessCoord.xy;
    vec2 uv = grid / u_tiles;
    float h = height_at(uv);
    vec3 world = vec3((uv.x - 0.5) * u_extent_m.x, h, (uv.y - 0.5) * u_extent_m.y);

    vec2 n = vec2(textureSize(u_height, 0));
    vec2 du = 1.0 / (n - 1.0);  // one sample spacing in uv
    float dhdx = (height_at(uv + vec2(du.x, 0.0)) - height_at(uv - vec2(du.x, 0.0))) / (2.0 * du.x * u_extent_m.x);
    float dhdz = (height_at(uv + vec2(0.0, du.y)) - height_at(uv - vec2(0.0, du.y))) / (2.0 * du.y * u_extent_m.y);
    vec3 normal = normalize(vec3(-dhdx, 1.0, -dhdz));

    // Material: grass low, rock on steep slopes and high up, snow on the highest flat parts.
    float hrel = clamp((h - u_height_range.x) / max(u_height_range.y - u_height_range.x, 1e-6), 0.0, 1.0);
    float slope = 1.0 - normal.y;
    vec3 grass = vec3(0.10, 0.22, 0.06);
    vec3 rock = vec3(0.28, 0.25, 0.22);
    vec3 snow = vec3(0.80, 0.82, 0.85);
    vec3 albedo = mix(grass, rock, smoothstep(0.45, 0.85, hrel + 1.5 * slope));
    albedo = mix(albedo, snow, smoothstep(0.80, 0.90, hrel) * (1.0 - smoothstep(0.15, 0.35, slope)));

#ifdef WIREFRAME
    e_level = p_level;
#else
    float sun = max(dot(normal, u_sun_dir), 0.0);
    float sky = 0.5 + 0.5 * normal.y;
    vec3 lit = albedo * (vec3(1.0, 0.95, 0.85) * 1.1 * sun + u_sky * 0.45 * sky);
    float fog = 1.0 - exp(-u_fog_density * distance(world, u_eye));
    e_color = mix(lit, u_sky, fog);
#endif
    gl_Position = u_view_proj * vec4(world, 1.0);
}
