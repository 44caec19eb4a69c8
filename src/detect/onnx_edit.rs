//! Rewrites fixed tensor dimensions of an ONNX model to symbolic ones, on the protobuf wire
//! format, so a model exported at 416x416 runs at any size. Only the few messages on the path
//! to the shapes are decoded and re-encoded; every other byte (the weights) is copied as is.
//!
//! Path: ModelProto.graph(7) -> GraphProto.input(11)/output(12) -> ValueInfoProto{name(1),
//! type(2)} -> TypeProto.tensor_type(1) -> Tensor.shape(2) -> TensorShapeProto.dim(1) ->
//! Dimension{dim_value(1) | dim_param(2)}.

#[derive(Debug)]
pub struct EditError(pub String);

fn varint(buf: &[u8], pos: &mut usize) -> Result<u64, EditError> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let b = *buf
            .get(*pos)
            .ok_or_else(|| EditError("truncated varint".into()))?;
        *pos += 1;
        v |= ((b & 0x7f) as u64) << shift;
        if b & 0x80 == 0 {
            return Ok(v);
        }
    }
    Err(EditError("varint too long".into()))
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// One field: number, wire type, and the whole encoded field (key included) or its payload.
struct Field<'a> {
    number: u32,
    wire: u8,
    raw: &'a [u8],
    payload: &'a [u8],
}

fn fields(buf: &[u8]) -> Result<Vec<Field<'_>>, EditError> {
    let mut out = Vec::new();
    let mut pos = 0;
    while pos < buf.len() {
        let start = pos;
        let key = varint(buf, &mut pos)?;
        let (number, wire) = ((key >> 3) as u32, (key & 7) as u8);
        let payload = match wire {
            0 => {
                let s = pos;
                varint(buf, &mut pos)?;
                &buf[s..pos]
            }
            1 => {
                pos += 8;
                buf.get(pos - 8..pos)
                    .ok_or_else(|| EditError("truncated fixed64".into()))?
            }
            2 => {
                let len = varint(buf, &mut pos)? as usize;
                let s = pos;
                pos = pos
                    .checked_add(len)
                    .filter(|&e| e <= buf.len())
                    .ok_or_else(|| EditError("truncated length-delimited field".into()))?;
                &buf[s..pos]
            }
            5 => {
                pos += 4;
                buf.get(pos - 4..pos)
                    .ok_or_else(|| EditError("truncated fixed32".into()))?
            }
            w => return Err(EditError(format!("unsupported wire type {w}"))),
        };
        out.push(Field {
            number,
            wire,
            raw: &buf[start..pos],
            payload,
        });
    }
    Ok(out)
}

fn put_bytes_field(out: &mut Vec<u8>, number: u32, payload: &[u8]) {
    put_varint(out, ((number as u64) << 3) | 2);
    put_varint(out, payload.len() as u64);
    out.extend_from_slice(payload);
}

/// Returns the new payload of the `index`-th matching field, or `None` to keep it.
type Edit<'a> = dyn FnMut(usize, &[u8]) -> Result<Option<Vec<u8>>, EditError> + 'a;

/// Copies `msg`, replacing the payload of length-delimited fields numbered `number` by
/// `edit(index, payload)` where it returns `Some`.
fn rewrite(msg: &[u8], number: u32, edit: &mut Edit<'_>) -> Result<Vec<u8>, EditError> {
    let mut out = Vec::with_capacity(msg.len() + 64);
    let mut index = 0;
    for f in fields(msg)? {
        if f.number == number && f.wire == 2 {
            let i = index;
            index += 1;
            if let Some(new) = edit(i, f.payload)? {
                put_bytes_field(&mut out, number, &new);
                continue;
            }
        }
        out.extend_from_slice(f.raw);
    }
    Ok(out)
}

fn value_info_name(vi: &[u8]) -> Result<String, EditError> {
    Ok(fields(vi)?
        .iter()
        .find(|f| f.number == 1 && f.wire == 2)
        .map(|f| String::from_utf8_lossy(f.payload).into_owned())
        .unwrap_or_default())
}

/// Rewrites the shape of one ValueInfoProto: dims at the given positions become `dim_param`s.
fn edit_value_info(vi: &[u8], dims: &[(usize, &str)]) -> Result<Vec<u8>, EditError> {
    rewrite(vi, 2, &mut |_, ty| {
        Ok(Some(rewrite(ty, 1, &mut |_, tensor| {
            Ok(Some(rewrite(tensor, 2, &mut |_, shape| {
                Ok(Some(rewrite(shape, 1, &mut |i, _dim| {
                    Ok(dims.iter().find(|(k, _)| *k == i).map(|(_, name)| {
                        let mut d = Vec::new();
                        put_bytes_field(&mut d, 2, name.as_bytes());
                        d
                    }))
                })?))
            })?))
        })?))
    })
}

/// Makes the listed dimensions of the named graph inputs and outputs symbolic.
/// `inputs`/`outputs`: (tensor name, [(dimension index, symbol)]).
pub fn make_dims_symbolic(
    model: &[u8],
    inputs: &[(&str, &[(usize, &str)])],
    outputs: &[(&str, &[(usize, &str)])],
) -> Result<Vec<u8>, EditError> {
    let mut seen = 0usize;
    let out = rewrite(model, 7, &mut |_, graph| {
        let g = rewrite(graph, 11, &mut |_, vi| {
            let name = value_info_name(vi)?;
            match inputs.iter().find(|(n, _)| *n == name) {
                Some((_, dims)) => {
                    seen += 1;
                    Ok(Some(edit_value_info(vi, dims)?))
                }
                None => Ok(None),
            }
        })?;
        let g = rewrite(&g, 12, &mut |_, vi| {
            let name = value_info_name(vi)?;
            match outputs.iter().find(|(n, _)| *n == name) {
                Some((_, dims)) => {
                    seen += 1;
                    Ok(Some(edit_value_info(vi, dims)?))
                }
                None => Ok(None),
            }
        })?;
        Ok(Some(g))
    })?;
    if seen != inputs.len() + outputs.len() {
        return Err(EditError(format!(
            "found {seen} of the {} tensors to edit ({:?}, {:?}): not the expected model",
            inputs.len() + outputs.len(),
            inputs.iter().map(|i| i.0).collect::<Vec<_>>(),
            outputs.iter().map(|o| o.0).collect::<Vec<_>>()
        )));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dim_value(v: u64) -> Vec<u8> {
        let mut d = Vec::new();
        put_varint(&mut d, 1 << 3);
        put_varint(&mut d, v);
        d
    }

    /// A hand-built ModelProto with one input [1,3,416,416] and an unrelated field after it.
    fn model() -> Vec<u8> {
        let mut shape = Vec::new();
        for v in [1u64, 3, 416, 416] {
            put_bytes_field(&mut shape, 1, &dim_value(v));
        }
        let mut tensor = Vec::new();
        put_varint(&mut tensor, 1 << 3);
        put_varint(&mut tensor, 1); // elem_type = float
        put_bytes_field(&mut tensor, 2, &shape);
        let mut ty = Vec::new();
        put_bytes_field(&mut ty, 1, &tensor);
        let mut vi = Vec::new();
        put_bytes_field(&mut vi, 1, b"images");
        put_bytes_field(&mut vi, 2, &ty);
        let mut graph = Vec::new();
        put_bytes_field(&mut graph, 1, b"node-bytes-kept");
        put_bytes_field(&mut graph, 11, &vi);
        let mut m = Vec::new();
        put_varint(&mut m, 1 << 3);
        put_varint(&mut m, 7); // ir_version
        put_bytes_field(&mut m, 7, &graph);
        m
    }

    #[test]
    fn rewrites_only_the_named_dims() {
        let m = model();
        let out =
            make_dims_symbolic(&m, &[("images", &[(2, "height"), (3, "width")])], &[]).unwrap();
        // Walk back down to the dims.
        let graph = fields(&out)
            .unwrap()
            .into_iter()
            .find(|f| f.number == 7)
            .unwrap()
            .payload
            .to_vec();
        let gf = fields(&graph).unwrap();
        assert_eq!(gf[0].payload, b"node-bytes-kept");
        let vi = gf.iter().find(|f| f.number == 11).unwrap().payload;
        let ty = fields(vi)
            .unwrap()
            .into_iter()
            .find(|f| f.number == 2)
            .unwrap()
            .payload
            .to_vec();
        let tensor = fields(&ty).unwrap()[0].payload.to_vec();
        let shape = fields(&tensor)
            .unwrap()
            .into_iter()
            .find(|f| f.number == 2)
            .unwrap()
            .payload
            .to_vec();
        let dims: Vec<Vec<u8>> = fields(&shape)
            .unwrap()
            .iter()
            .map(|f| f.payload.to_vec())
            .collect();
        assert_eq!(dims[0], dim_value(1));
        assert_eq!(dims[1], dim_value(3));
        let d2 = fields(&dims[2]).unwrap();
        assert_eq!((d2[0].number, d2[0].payload), (2, &b"height"[..]));
        let d3 = fields(&dims[3]).unwrap();
        assert_eq!((d3[0].number, d3[0].payload), (2, &b"width"[..]));
        // A model without the tensor is refused by name.
        let e = make_dims_symbolic(&m, &[("input", &[(2, "h")])], &[]).unwrap_err();
        assert!(e.0.contains("found 0 of the 1"), "{}", e.0);
        assert!(make_dims_symbolic(&m[..m.len() - 3], &[("images", &[])], &[]).is_err());
    }
}
