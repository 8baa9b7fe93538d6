// Conformity to every interface of a labelled volume (docs/labels.md): repeated two-material
// clips of the whole mesh. Clip k runs the paper's two passes (§3.3.1 shifts, §3.3.2 the Fig. 7
// splits, the Steiner wedge) against the indicator of material k versus the materials after it
// (LabelClipIndicator). The tets not yet assigned become material k on its inside; the tets
// assigned by earlier clips keep their material and are split with the rest wherever an edge of
// theirs is cut, so that every face is split the same way from both sides. The cut points on the
// earlier interfaces are the triple lines and quadruple points, found by the indicator along
// those edges.
#pragma once
#include <cstdint>
#include <vector>

#include "base/common.hpp"
#include "base/mesh.hpp"
#include "base/options.hpp"
#include "labels/label_field.hpp"

namespace bcc {

// The conforming mesh of the box for every material index m with keep[m] != 0: points, tets,
// material per tet (mesh.material), boundary triangles (mesh.faces, face_patch: PATCH_INTERFACE
// between two materials, kept or not, else the box face) with the material each bounds
// (face_material, outward for it: the lower index between two kept ones) and the other side's
// (face_other, -1 on the box). Consumes the template.
// clips[k] is clip k's indicator (< 0 on material k's side); material clips.size() is what no
// clip takes.
TetMesh conform_labels(TemplateMesh&& tmpl, const std::vector<const Indicator*>& clips, const Box& box,
                       const MeshOptions& opt, const std::vector<uint8_t>& keep, const Progress& progress);

// The whole pipeline of materials: refinement by refine_ind, conform_labels, smoothing with the
// nodes between two materials re-projected onto `surface` (an indicator without a zero keeps
// them in place) and the junctions fixed.
TetMesh generate_materials(const std::vector<const Indicator*>& clips, const Indicator& refine_ind,
                           const Indicator& surface, const Box& box, const MeshOptions& opt,
                           const std::vector<uint8_t>& keep, const Progress& progress);

// A labelled volume: the clips of LabelClipIndicator, the refinement of LabelRefineIndicator, the
// smoothing surface of LabelPairIndicator.
TetMesh generate_labels(const LabelField& field, const Box& box, const MeshOptions& opt,
                        const std::vector<uint8_t>& keep, const Progress& progress);

// Objects in priority order (CSG materials): clip k is object k's indicator, so an earlier object
// wins where they overlap; the last material is the rest of the box. Smoothing re-projects a node
// between two materials onto the earlier one's surface (smooth_objects).
TetMesh generate_objects(const std::vector<const Indicator*>& objects, const Box& box, const MeshOptions& opt,
                         const std::vector<uint8_t>& keep, const Progress& progress);

namespace conformity {
struct Work;
// The boundary and interface triangles of a labelled working mesh into out (label_faces.cpp).
void extract_label_faces(const Work& w, TetMesh& out, int threads);
}  // namespace conformity

}  // namespace bcc
