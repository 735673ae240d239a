//! Several structures in one scene. The scene's structure section is one
//! `[structure]` table or an array of tables (`[[structure]]`, each with an
//! optional `name`, default `structure0`, `structure1`, … by index).
//! [`split_scene`] turns an array into one scene document per structure
//! (the original text with `structure` replaced by that one table, and
//! only that structure's probes); [`Structures`] holds one independent
//! [`Solver`] per structure and presents them as one: nodes, fields,
//! probes and energies concatenated or summed in the scene's order.
//!
//! A single table is passed through untouched: its document, messages,
//! numbers and probe order are those of a lone [`Solver`].

use crate::config::{parse_scene, Frame, StructureScene, StructureSection};
use crate::newmark::State;
use crate::solver::{probe_axis, Solver};
use crate::StructureError;
use rayon::prelude::*;
use scene::{ProbeSpec, RunSection, SceneDoc, SceneError};
use serde::Deserialize;
use toml_edit::{DocumentMut, Item, Table, TableLike, Value};

/// One structure's share of a scene: its name and its own document.
#[derive(Clone, Debug)]
pub struct Part {
    pub name: String,
    /// The scene with `structure` replaced by this structure's table and
    /// only its structure probes; `file` names the structure
    /// (`"{file} structure[1] (right)"`) for the errors that are not
    /// scene errors (a singular model, a numerical fault).
    pub doc: SceneDoc,
}

/// The keys every structure shares, read from the whole scene.
#[derive(Deserialize)]
struct Common {
    run: RunSection,
    #[serde(default)]
    probe: Vec<ProbeSpec>,
}

/// A structure validated on its own document, before probes are assigned.
struct Checked {
    doc: SceneDoc,
    section: StructureSection,
    frame: Frame,
}

/// Split a scene into its structures. A single `[structure]` table (or a
/// scene without one, refused later as now) gives one part whose document
/// is `doc` itself. An array of tables gives one part per element; it is
/// refused when empty, when two structures share a name, when their `dt`
/// differ, or when a structure probe lies on none of them. Each structure
/// probe belongs to the first structure it lies on.
pub fn split_scene(doc: &SceneDoc) -> Result<Vec<Part>, StructureError> {
    // Text that does not parse is left to the single structure's parse,
    // which reports it as a single scene's would be.
    let tree: Option<DocumentMut> = doc.text.parse().ok();
    let tables = match &tree {
        Some(t) => structure_tables(doc, t)?,
        None => None,
    };
    let (Some(tree), Some(tables)) = (tree, tables) else {
        return Ok(vec![single(doc)]);
    };
    let common: Common = doc.parse()?;
    common.run.validate(doc)?;
    scene::validate_probes(doc, &common.probe)?;
    let names = part_names(doc, &tables)?;
    let probe_free = |i: usize| common.probe.get(i).is_none_or(|p| !p.kind.is_structure());
    let mut checked = Vec::with_capacity(tables.len());
    for (k, table) in tables.iter().enumerate() {
        let sub = sub_doc(doc, &tree, k, &names[k], table, &probe_free);
        let (s, frame) = parse_scene(&sub).map_err(|e| relocate(e, doc, k))?;
        checked.push(Checked {
            doc: sub,
            section: s.structure,
            frame,
        });
    }
    check_dt(doc, &checked)?;
    let owner = probe_owners(doc, &common.probe, &checked)?;
    Ok(tables
        .iter()
        .enumerate()
        .map(|(k, table)| {
            let keep = |i: usize| owner.get(i).copied().flatten().is_none_or(|o| o == k);
            Part {
                name: names[k].clone(),
                doc: sub_doc(doc, &tree, k, &names[k], table, &keep),
            }
        })
        .collect())
}

/// A scene of one structure: `doc` itself, named by its `structure.name`
/// or `structure0`.
fn single(doc: &SceneDoc) -> Part {
    let name = doc
        .text
        .parse::<DocumentMut>()
        .ok()
        .and_then(|t| Some(t.get("structure")?.get("name")?.as_str()?.to_string()));
    Part {
        name: name.unwrap_or_else(|| "structure0".to_string()),
        doc: doc.clone(),
    }
}

/// The tables of an array of structures (`[[structure]]`, or an inline
/// array of inline tables); None for anything else (a single table).
fn structure_tables(doc: &SceneDoc, tree: &DocumentMut) -> Result<Option<Vec<Table>>, SceneError> {
    let tables: Vec<Table> = match tree.get("structure") {
        Some(Item::ArrayOfTables(a)) => a.iter().cloned().collect(),
        Some(Item::Value(Value::Array(a))) => a
            .iter()
            .enumerate()
            .map(|(k, v)| match v {
                Value::InlineTable(t) => Ok(t.clone().into_table()),
                _ => Err(doc.invalid(format!("structure[{k}]"), "must be a table")),
            })
            .collect::<Result<_, _>>()?,
        _ => return Ok(None),
    };
    if tables.is_empty() {
        return Err(doc.invalid(
            "structure",
            "an empty array of structures: give at least one [[structure]] table",
        ));
    }
    Ok(Some(tables))
}

/// Each structure's name (its `name`, else `structure{k}`): non-empty and
/// distinct. A `name` that is not a string is left to the section's own
/// parse, which names it.
fn part_names(doc: &SceneDoc, tables: &[Table]) -> Result<Vec<String>, SceneError> {
    let mut names: Vec<String> = Vec::with_capacity(tables.len());
    for (k, t) in tables.iter().enumerate() {
        let name = match t.get("name").and_then(|v| v.as_str()) {
            Some(n) => n.to_string(),
            None => format!("structure{k}"),
        };
        if name.trim().is_empty() {
            return Err(doc.invalid(format!("structure[{k}].name"), "must be non-empty"));
        }
        if let Some(j) = names.iter().position(|n| *n == name) {
            return Err(doc.invalid(
                format!("structure[{k}].name"),
                format!("`{name}` is already the name of structure[{j}]: names must differ"),
            ));
        }
        names.push(name);
    }
    Ok(names)
}

/// Structure `k`'s document: the scene with `structure` = `table` and the
/// probes `keep` accepts (by index in the scene's `[[probe]]` list).
fn sub_doc(
    doc: &SceneDoc,
    tree: &DocumentMut,
    k: usize,
    name: &str,
    table: &Table,
    keep: &dyn Fn(usize) -> bool,
) -> SceneDoc {
    let mut t = tree.clone();
    t.insert("structure", Item::Table(table.clone()));
    let mut i = 0;
    let mut next = || {
        let kept = keep(i);
        i += 1;
        kept
    };
    match t.get_mut("probe") {
        Some(Item::ArrayOfTables(a)) => a.retain(|_| next()),
        Some(Item::Value(Value::Array(a))) => a.retain(|_| next()),
        _ => {}
    }
    SceneDoc {
        file: format!("{} structure[{k}] ({name})", doc.file),
        text: t.to_string(),
    }
}

/// All structures share `dt`: the coupler makes its windows whole
/// multiples of the structure's step.
fn check_dt(doc: &SceneDoc, checked: &[Checked]) -> Result<(), SceneError> {
    let dt0 = checked.first().map_or(0.0, |c| c.section.dt);
    for (k, c) in checked.iter().enumerate().skip(1) {
        if c.section.dt != dt0 {
            return Err(doc.invalid(
                format!("structure[{k}].dt"),
                format!(
                    "{} s differs from structure[0].dt = {dt0} s: all structures share one \
                     time step (the coupling windows are whole multiples of it)",
                    c.section.dt
                ),
            ));
        }
    }
    Ok(())
}

/// The structure each probe belongs to: the first one a structure probe
/// lies on; None for the other kinds. A structure probe on none of them is
/// an error naming `probe[i].position`.
fn probe_owners(
    doc: &SceneDoc,
    probes: &[ProbeSpec],
    checked: &[Checked],
) -> Result<Vec<Option<usize>>, StructureError> {
    let mut owner = Vec::with_capacity(probes.len());
    for (i, p) in probes.iter().enumerate() {
        if !p.kind.is_structure() {
            owner.push(None);
            continue;
        }
        let pt = p.point(doc, i)?;
        probe_axis(doc, i, p)?;
        let key = format!("probe[{i}].position");
        let on = |c: &Checked| c.section.check_on(&c.doc, &c.frame, &key, pt).is_ok();
        let k = checked.iter().position(on).ok_or_else(|| {
            doc.invalid(
                &key,
                format!(
                    "probe `{}` at [{}, {}, {}] lies on none of the {} structures",
                    p.name,
                    pt[0],
                    pt[1],
                    pt[2],
                    checked.len()
                ),
            )
        })?;
        owner.push(Some(k));
    }
    Ok(owner)
}

/// A scene error of structure `k`'s document, moved to the scene's file: a
/// key `structure…` becomes `structure[k]…`; a parse error takes the line
/// and column of the key in the scene's text. Other errors are returned as
/// they are.
fn relocate(e: SceneError, doc: &SceneDoc, k: usize) -> SceneError {
    let indexed = |key: &str| match key.strip_prefix("structure") {
        Some(rest) if rest.is_empty() || rest.starts_with(['.', '[']) => {
            format!("structure[{k}]{rest}")
        }
        _ => key.to_string(),
    };
    match &e {
        // A check after parsing: the scene's own file, the indexed key.
        SceneError::Invalid { key, reason, .. } => SceneError::Invalid {
            file: doc.file.clone(),
            key: indexed(key),
            reason: reason.clone(),
        },
        SceneError::Parse {
            key: Some(key),
            message,
            ..
        } => {
            let key = indexed(key);
            let Some(offset) = key_offset(&doc.text, &key) else {
                return e;
            };
            let (line, column) = scene::load::line_col(&doc.text, offset);
            SceneError::Parse {
                file: doc.file.clone(),
                line,
                column,
                key: Some(key),
                message: message.clone(),
            }
        }
        _ => e,
    }
}

/// Byte offset in `text` of the dotted key `key` (`structure[1].load[0].time`):
/// the key itself, or the header of an array element.
fn key_offset(text: &str, key: &str) -> Option<usize> {
    let doc = toml_edit::Document::parse(text).ok()?;
    let mut segs = Vec::new();
    for part in key.split('.') {
        let mut pieces = part.split('[');
        segs.push(Seg::Key(pieces.next()?));
        for idx in pieces {
            segs.push(Seg::Index(idx.strip_suffix(']')?.parse().ok()?));
        }
    }
    in_table(doc.as_table(), &segs).map(|r| r.start)
}

enum Seg<'a> {
    Key(&'a str),
    Index(usize),
}

type Span = Option<std::ops::Range<usize>>;

fn in_table(t: &dyn TableLike, segs: &[Seg]) -> Span {
    let (Seg::Key(name), rest) = segs.split_first()? else {
        return None;
    };
    let (key, item) = t.get_key_value(name)?;
    if rest.is_empty() {
        return key.span();
    }
    match (item, rest.first()?) {
        (Item::ArrayOfTables(a), Seg::Index(i)) => {
            let t = a.get(*i)?;
            if rest.len() == 1 {
                t.span()
            } else {
                in_table(t, &rest[1..])
            }
        }
        (Item::Value(v), _) => in_value(v, rest),
        (Item::Table(t), Seg::Key(_)) => in_table(t, rest),
        _ => None,
    }
}

fn in_value(v: &Value, segs: &[Seg]) -> Span {
    match (v, segs.first()) {
        (_, None) => v.span(),
        (Value::Array(a), Some(Seg::Index(i))) => in_value(a.get(*i)?, &segs[1..]),
        (Value::InlineTable(t), Some(Seg::Key(_))) => in_table(t, segs),
        _ => None,
    }
}

/// One independent [`Solver`] per structure of a scene, in the scene's
/// order, advanced together over the same windows.
pub struct Structures {
    solvers: Vec<Solver>,
    names: Vec<String>,
    /// Node offsets: structure `k`'s nodes are `offsets[k]..offsets[k + 1]`
    /// of the concatenation.
    offsets: Vec<usize>,
}

impl Structures {
    /// Build from a scene document (validates it; see [`split_scene`]).
    /// Returns each structure's scene as its solver read it.
    pub fn from_doc(doc: &SceneDoc) -> Result<(Self, Vec<StructureScene>), StructureError> {
        let parts = split_scene(doc)?;
        let several = parts.len() > 1;
        let mut solvers = Vec::with_capacity(parts.len());
        let mut scenes = Vec::with_capacity(parts.len());
        for (k, p) in parts.iter().enumerate() {
            let (s, sc) = Solver::from_doc(&p.doc).map_err(|e| match e {
                StructureError::Scene(e) if several => StructureError::Scene(relocate(e, doc, k)),
                e if several => prefixed(&p.doc.file, e),
                e => e,
            })?;
            solvers.push(s);
            scenes.push(sc);
        }
        let names = parts.into_iter().map(|p| p.name).collect();
        Ok((Self::new(solvers, names), scenes))
    }

    /// Structures from their solvers and names (one name per solver).
    pub fn new(solvers: Vec<Solver>, names: Vec<String>) -> Self {
        let mut offsets = vec![0];
        for s in &solvers {
            offsets.push(offsets[offsets.len() - 1] + s.model.n_nodes());
        }
        Self {
            solvers,
            names,
            offsets,
        }
    }

    pub fn len(&self) -> usize {
        self.solvers.len()
    }

    pub fn is_empty(&self) -> bool {
        self.solvers.is_empty()
    }

    pub fn solvers(&self) -> &[Solver] {
        &self.solvers
    }

    pub fn solvers_mut(&mut self) -> &mut [Solver] {
        &mut self.solvers
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Node offsets into the concatenation (one more than structures).
    pub fn node_offsets(&self) -> &[usize] {
        &self.offsets
    }

    /// Nodes of all structures.
    pub fn n_nodes(&self) -> usize {
        self.offsets[self.offsets.len() - 1]
    }

    /// The shared structure time step, s.
    pub fn dt(&self) -> f64 {
        self.solvers.first().map_or(0.0, |s| s.dt)
    }

    /// Time of the state (every structure is at the same time), s.
    pub fn t(&self) -> f64 {
        self.solvers.first().map_or(0.0, |s| s.state.t)
    }

    /// "structure[k] (name)" for messages.
    pub fn label(&self, k: usize) -> String {
        let name = self.names.get(k).map_or("", String::as_str);
        format!("structure[{k}] ({name})")
    }

    /// Apply `f` to every solver (in parallel when there are several) and
    /// return the results in order; the first error in the scene's order
    /// names its structure.
    fn each<T: Send>(
        &mut self,
        f: impl Fn(&mut Solver) -> Result<T, StructureError> + Sync + Send,
    ) -> Result<Vec<T>, StructureError> {
        if let [s] = self.solvers.as_mut_slice() {
            return Ok(vec![f(s)?]);
        }
        let results: Vec<_> = self.solvers.par_iter_mut().map(f).collect();
        let mut out = Vec::with_capacity(results.len());
        for (k, r) in results.into_iter().enumerate() {
            out.push(r.map_err(|e| prefixed(&self.label(k), e))?);
        }
        Ok(out)
    }

    /// Concatenation of `f` over the structures, in order.
    fn concat<T>(&self, f: impl Fn(&Solver) -> Vec<T>) -> Vec<T> {
        match self.solvers.as_slice() {
            [s] => f(s),
            all => all.iter().flat_map(f).collect(),
        }
    }

    /// Sum of `f` over the structures, in order (one structure: its value).
    fn sum(&self, f: impl Fn(&Solver) -> f64) -> f64 {
        let mut values = self.solvers.iter().map(f);
        let first = values.next().unwrap_or(0.0);
        values.fold(first, |a, b| a + b)
    }

    /// Reference nodes of all structures, scene coordinates.
    pub fn nodes(&self) -> Vec<[f64; 3]> {
        self.concat(|s| s.model.nodes.clone())
    }

    /// Each node's structure normal.
    pub fn normals(&self) -> Vec<[f64; 3]> {
        self.concat(|s| vec![s.model.normal(); s.model.n_nodes()])
    }

    /// Each node's tributary area, m² (beam: length × width).
    pub fn tributary_areas(&self) -> Vec<f64> {
        self.concat(|s| s.model.tributary_areas())
    }

    /// Each node's structure index; empty for a single structure.
    pub fn parts(&self) -> Vec<u32> {
        if self.len() < 2 {
            return Vec::new();
        }
        (0..self.len())
            .flat_map(|k| vec![k as u32; self.offsets[k + 1] - self.offsets[k]])
            .collect()
    }

    /// The surface elements of all structures (quadrilaterals of plates,
    /// segments of beams), as indices into [`Structures::nodes`].
    pub fn surface_elements(&self) -> Vec<Vec<u32>> {
        let mut out = Vec::new();
        for (s, &o) in self.solvers.iter().zip(&self.offsets) {
            out.extend(
                s.model
                    .surface_elements()
                    .iter()
                    .map(|e| e.iter().map(|&i| (i + o) as u32).collect()),
            );
        }
        out
    }

    /// Element quads of all structures, as indices into [`Structures::nodes`].
    pub fn quads(&self) -> Vec<[usize; 4]> {
        let mut out = Vec::new();
        for (s, &o) in self.solvers.iter().zip(&self.offsets) {
            out.extend(s.model.quads().iter().map(|q| q.map(|i| i + o)));
        }
        out
    }

    pub fn probe_names(&self) -> Vec<String> {
        self.concat(Solver::probe_names)
    }

    pub fn probe_values(&self) -> Vec<f64> {
        self.concat(Solver::probe_values)
    }

    /// Set the coupler's nodal forces, 3 per node over all nodes in order.
    pub fn set_nodal_forces(&mut self, forces: &[f64]) -> Result<(), StructureError> {
        if let [s] = self.solvers.as_mut_slice() {
            return s.set_nodal_forces(forces);
        }
        let n = self.n_nodes();
        if forces.len() != 3 * n {
            return Err(StructureError::Input(format!(
                "force field has {} values; expected 3 per node for {n} nodes",
                forces.len()
            )));
        }
        for k in 0..self.len() {
            let part = &forces[3 * self.offsets[k]..3 * self.offsets[k + 1]];
            if let Err(e) = self.solvers[k].set_nodal_forces(part) {
                return Err(prefixed(&self.label(k), e));
            }
        }
        Ok(())
    }

    /// Advance every structure by `window` (s); the most sub-steps taken.
    pub fn advance(&mut self, window: f64) -> Result<u32, StructureError> {
        let steps = self.each(|s| s.advance(window))?;
        Ok(steps.into_iter().max().unwrap_or(0))
    }

    /// One step of size `h` ending at `t_next` for every structure.
    pub fn step_to(&mut self, h: f64, t_next: f64) -> Result<(), StructureError> {
        self.each(|s| s.step_to(h, t_next)).map(|_| ())
    }

    pub fn nodal_displacement(&self) -> Vec<f64> {
        self.concat(Solver::nodal_displacement)
    }

    pub fn nodal_velocity(&self) -> Vec<f64> {
        self.concat(Solver::nodal_velocity)
    }

    pub fn nodal_w(&self) -> Vec<f64> {
        self.concat(Solver::nodal_w)
    }

    pub fn nodal_von_mises(&self) -> Vec<f64> {
        self.concat(Solver::nodal_von_mises)
    }

    /// Rotations and angular velocities (3 per node) of all nodes when any
    /// structure has them (the co-rotational beam), zeros for the others;
    /// None when none has.
    pub fn nodal_rotations(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        let each: Vec<_> = self.solvers.iter().map(Solver::nodal_rotations).collect();
        if each.iter().all(Option::is_none) {
            return None;
        }
        let (mut rot, mut omega) = (Vec::new(), Vec::new());
        for (s, r) in self.solvers.iter().zip(each) {
            let (a, b) = r.unwrap_or_else(|| {
                let zero = vec![0.0; 3 * s.model.n_nodes()];
                (zero.clone(), zero)
            });
            rot.extend(a);
            omega.extend(b);
        }
        Some((rot, omega))
    }

    pub fn kinetic_energy(&self) -> f64 {
        self.sum(Solver::kinetic_energy)
    }

    pub fn strain_energy(&self) -> f64 {
        self.sum(Solver::strain_energy)
    }

    /// Unknowns of all structures.
    pub fn nfree(&self) -> usize {
        self.solvers.iter().map(Solver::nfree).sum()
    }

    /// Factorizations of all structures.
    pub fn factorizations(&self) -> usize {
        self.solvers.iter().map(Solver::factorizations).sum()
    }

    /// Every structure's state, in order.
    pub fn states(&self) -> Vec<State> {
        self.solvers.iter().map(|s| s.state.clone()).collect()
    }

    /// Set every structure's state: one per structure, each with the
    /// structure's DOFs, or an error naming the first that does not fit.
    pub fn set_states(&mut self, states: Vec<State>) -> Result<(), StructureError> {
        self.check_states(&states)?;
        for (s, st) in self.solvers.iter_mut().zip(states) {
            s.state = st;
        }
        Ok(())
    }

    /// Do `states` fit: one per structure, each of its DOFs?
    pub fn check_states(&self, states: &[State]) -> Result<(), StructureError> {
        if states.len() != self.len() {
            return Err(StructureError::State(format!(
                "{} structure states for {} structures",
                states.len(),
                self.len()
            )));
        }
        for (k, (s, st)) in self.solvers.iter().zip(states).enumerate() {
            let n = s.nfree();
            if st.y.len() != n || st.v.len() != n || st.a.len() != n {
                return Err(StructureError::State(format!(
                    "{}: the state has {} DOFs, this model {n}",
                    self.label(k),
                    st.y.len()
                )));
            }
        }
        Ok(())
    }
}

/// `e` with `what` (a structure's label) in front of its message.
fn prefixed(what: &str, e: StructureError) -> StructureError {
    match e {
        StructureError::Scene(e) => StructureError::Scene(e),
        StructureError::Input(m) => StructureError::Input(format!("{what}: {m}")),
        StructureError::Singular(m) => StructureError::Singular(format!("{what}: {m}")),
        StructureError::Numerical(m) => StructureError::Numerical(format!("{what}: {m}")),
        StructureError::State(m) => StructureError::State(format!("{what}: {m}")),
    }
}
