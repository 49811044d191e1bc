/** Step 1: one auxiliary image per link of the chain; the service detects every plate in it; the
 * plates found are drawn over the preview in the paper's colours, with corners and RMS, and a
 * link whose plates are missing, swapped or weak is flagged with what to do. */
import { useEffect, useRef, useState } from 'react';
import { ApiError } from '../api/client';
import { api } from '../api/service';
import { ChainGraph, type LinkStatus } from '../components/charts';
import { DetectionPreview, PlateLegend } from '../components/images';
import { Card, FileButton, Msg } from '../components/ui';
import { NextBestView } from '../components/NextBestView';
import { useWizard } from '../state/context';
import { judgeDetections } from '../state/hydrate';
import { auxCameraKey, robotCameraKey, type LinkDraft } from '../state/wizard';

export const IMAGE_ACCEPT = 'image/png,image/jpeg,image/tiff,image/bmp,.png,.jpg,.jpeg,.tif,.tiff,.bmp';

export function linkStatus(l: LinkDraft): LinkStatus {
  if (!l.image) return 'empty';
  if (l.flags.some((f) => f.code === 'missing' || f.code === 'swapped')) return 'bad';
  if (l.flags.some((f) => f.code === 'weak')) return 'weak';
  return 'ok';
}

export function ChainStep() {
  const { state, dispatch, refresh } = useWizard();
  const order = state.setup.chainOrder;
  const cams = state.setup.cameras;
  const [camera, setCamera] = useState(() => auxCameraKey(state));
  const asked = useRef(new Set<string>());

  // Images stored without detections (e.g. imported bundles): ask the service once per image.
  useEffect(() => {
    state.chain.links.forEach((l, index) => {
      if (!l.image || l.detected || !state.sessionId || asked.current.has(l.image.imageId)) return;
      asked.current.add(l.image.imageId);
      api.detections(l.image.imageId, state.sessionId, l.camera)
        .then((d) => {
          const j = judgeDetections(d, l.plates, 0.5, state.chain.links.map((x) => x.plates));
          dispatch({ type: 'linkDetections', index, found: j.found, flags: j.flags });
        })
        .catch((e) => dispatch({ type: 'linkDetections', index, found: [], flags: [{ code: 'error', message: e instanceof ApiError ? e.message : String(e) }] }));
    });
  }, [state.chain.links, state.sessionId, dispatch]);

  const upload = async (index: number, file: File) => {
    const link = state.chain.links[index];
    dispatch({ type: 'linkUploading', index });
    try {
      // Upload first: a refused file leaves the link as it was.
      const img = await api.uploadImage(file);
      if (link.image?.itemId) {
        await api.deleteChainLink(state.sessionId!, Number(link.image.itemId));
      }
      // Stored under the operator's own file name (numbered only when another link uses it).
      const taken = state.chain.links.some((l, k) => k !== index && l.image?.fileName === file.name);
      const filename = taken ? `chain/${String(index + 1).padStart(2, '0')}-${file.name}` : `chain/${file.name}`;
      const out = await api.addChainLink(state.sessionId!, { image_id: img.id, camera, plates: link.plates, filename });
      const j = judgeDetections(out.detection, link.plates, 0.5, state.chain.links.map((l) => l.plates));
      dispatch({
        type: 'linkResult',
        index,
        image: { imageId: String(img.id), fileName: file.name, width: img.width, height: img.height, itemId: String(out.index) },
        found: j.found,
        flags: j.flags.filter((f) => f.code !== 'pending'),
      });
      void refresh();
    } catch (e) {
      dispatch({ type: 'linkError', index, error: e instanceof ApiError ? e.message : String(e) });
    }
  };

  const remove = async (index: number) => {
    const link = state.chain.links[index];
    try {
      if (link.image?.itemId) await api.deleteChainLink(state.sessionId!, Number(link.image.itemId));
      dispatch({ type: 'clearLink', index });
      await refresh();
    } catch (e) {
      dispatch({ type: 'linkError', index, error: e instanceof ApiError ? e.message : String(e) });
    }
  };

  if (order.length < 2) {
    return (
      <Card title="No chain">
        <p>The robot camera sees the reference plate itself (chain length 0): no chain images are needed.</p>
      </Card>
    );
  }
  return (
    <div>
      <Card title="The chain">
        <ChainGraph
          order={order}
          testid="chain-graph"
          camera={robotCameraKey(state)}
          links={state.chain.links.map((l, i) => ({ plates: l.plates, status: linkStatus(l), label: `image ${i + 1}` }))}
        />
        <p className="hint">Green: both plates found and sharp. Orange: weak. Red: a plate is missing or the image belongs to another link. Dashed: no image yet.</p>
        {cams.length > 1 && (
          <label className="field" style={{ maxWidth: 360 }}>
            <span className="lbl">Camera of the chain images</span>
            <select value={camera} data-testid="chain-camera" disabled={state.readOnly} onChange={(e) => setCamera(e.target.value)}>
              {cams.map((c) => <option key={c.key} value={c.key}>{c.key}</option>)}
            </select>
          </label>
        )}
      </Card>
      <NextBestView prefer="chain_image" />
      {state.chain.links.map((l, i) => (
        <Card
          key={`${l.plates[0]}-${l.plates[1]}`}
          title={`Link ${i + 1}: ${l.plates[0]} → ${l.plates[1]}`}
          testid={`link-${i}`}
          actions={
            !state.readOnly && (
              <>
                {l.image?.itemId && <span className="badge ok" data-testid={`link-${i}-stored`}>stored</span>}
                {l.image && (
                  <button type="button" className="btn small danger" data-testid={`link-${i}-remove`} disabled={l.uploading} onClick={() => remove(i)}>Remove</button>
                )}
                <FileButton
                  label={l.uploading ? 'Uploading…' : l.image ? 'Replace image' : 'Upload image'}
                  accept={IMAGE_ACCEPT}
                  testid={`link-${i}-file`}
                  primary={!l.image}
                  disabled={l.uploading}
                  onFiles={([f]) => upload(i, f)}
                />
              </>
            )
          }
        >
          <p className="hint">Photograph {l.plates[0]} and {l.plates[1]} together with the auxiliary camera, both plates whole and sharp.</p>
          {l.error && <Msg kind="error" testid={`link-${i}-error`}>{l.error}</Msg>}
          {l.image && (
            <div className="media-row">
              <DetectionPreview
                imageId={l.image.imageId}
                width={l.image.width ?? Number(cams.find((c) => c.key === l.camera)?.width ?? 1600)}
                height={l.image.height ?? Number(cams.find((c) => c.key === l.camera)?.height ?? 1200)}
                found={l.found}
                order={order}
                testid={`link-${i}-preview`}
                alt={`Chain image of ${l.plates[0]} and ${l.plates[1]}: ${l.image.fileName}`}
              />
              <div>
                <p className="hint">{l.image.fileName}</p>
                <PlateLegend found={l.found} expected={l.plates} order={order} testid={`link-${i}-legend`} />
                {!l.detected && <p className="muted">Detecting plates…</p>}
                {l.flags.map((f, k) => (
                  <Msg key={k} kind={f.code === 'weak' ? 'warn' : 'error'} testid={`link-${i}-flag-${f.code}`}>{f.message}</Msg>
                ))}
                {l.detected && !l.flags.length && <Msg kind="ok" testid={`link-${i}-ok`}>Both plates found.</Msg>}
              </div>
            </div>
          )}
        </Card>
      ))}
    </div>
  );
}
