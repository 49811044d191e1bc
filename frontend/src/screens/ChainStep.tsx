/** Step 1: one or more auxiliary images per link of the chain; the service detects every plate in
 * each; the plates found are drawn over the preview in the paper's colours, with corners and RMS,
 * and an image whose plates are missing, swapped or weak is flagged with what to do. A link with
 * several images can lose a bad one (the run leaves it out with a warning); a link without a
 * usable image stops the run. */
import { useEffect, useRef, useState } from 'react';
import { isUnreachable, messageOf } from '../api/client';
import { clearLost, markLost } from '../components/Connection';
import { api } from '../api/service';
import { ChainGraph, type LinkStatus } from '../components/charts';
import { DetectionPreview, PlateLegend } from '../components/images';
import { Card, FileButton, Msg } from '../components/ui';
import { NextBestView } from '../components/NextBestView';
import { useWizard } from '../state/context';
import { judgeDetections } from '../state/hydrate';
import { auxCameraKey, robotCameraKey, unusable, type LinkDraft, type LinkImage } from '../state/wizard';

export const IMAGE_ACCEPT = 'image/png,image/jpeg,image/tiff,image/bmp,.png,.jpg,.jpeg,.tif,.tiff,.bmp';

export function linkStatus(l: LinkDraft): LinkStatus {
  if (!l.images.length) return 'empty';
  const usable = l.images.filter((i) => !unusable(i));
  if (!usable.length) return 'bad';
  if (usable.length < l.images.length || usable.some((i) => i.flags.some((f) => f.code === 'weak'))) return 'weak';
  return 'ok';
}

const countLabel = (n: number) => (n === 1 ? '1 image' : `${n} images`);

export function ChainStep() {
  const { state, dispatch, refresh, onStale } = useWizard();
  const order = state.setup.chainOrder;
  const cams = state.setup.cameras;
  const [camera, setCamera] = useState(() => auxCameraKey(state));
  const asked = useRef(new Set<string>());
  const pairs = state.chain.links.map((x) => x.plates);
  /** Uploads that got no answer (the connection dropped), by link: the file, the image it was to
   * replace, and the chain items the service held before (to tell whether it landed after all). */
  const [lost, setLost] = useState<Record<number, { file: File; replaces?: LinkImage; known: string[] }>>({});

  // Images stored without detections (e.g. imported bundles): ask the service once per image.
  useEffect(() => {
    state.chain.links.forEach((l, index) => {
      for (const li of l.images) {
        if (li.detected || !state.sessionId || asked.current.has(li.image.imageId)) continue;
        asked.current.add(li.image.imageId);
        api.detections(li.image.imageId, state.sessionId, l.camera)
          .then((d) => {
            const j = judgeDetections(d, l.plates, 0.5, pairs);
            dispatch({ type: 'linkDetections', index, imageId: li.image.imageId, found: j.found, flags: j.flags });
          })
          .catch((e) => dispatch({ type: 'linkDetections', index, imageId: li.image.imageId, found: [], flags: [{ code: 'error', message: messageOf(e) }] }));
      }
    });
  }, [state.chain.links, state.sessionId, dispatch, pairs]);

  /** Store `file` as an image of link `index`: added, or in place of `replaces` in one request
   * (a refused file leaves the stored image as it was). */
  const upload = async (index: number, file: File, replaces?: LinkImage) => {
    const link = state.chain.links[index];
    const known = state.chain.links.flatMap((l) => l.images.map((x) => x.image.itemId ?? ''));
    dispatch({ type: 'linkUploading', index });
    try {
      const img = await api.uploadImage(file);
      // Stored under the operator's own file name (numbered only when another image uses it).
      const taken = state.chain.links.some((l) => l.images.some((x) => x !== replaces && x.image.fileName === file.name));
      const n = link.images.length + (replaces ? 0 : 1);
      const filename = taken ? `chain/${String(index + 1).padStart(2, '0')}${n > 1 ? `-${n}` : ''}-${file.name}` : `chain/${file.name}`;
      const out = await api.addChainLink(state.sessionId!, {
        image_id: img.id, camera, plates: link.plates, filename,
        replaces: replaces?.image.itemId ? Number(replaces.image.itemId) : undefined,
      });
      const j = judgeDetections(out.detection, link.plates, 0.5, pairs);
      dispatch({
        type: 'linkResult',
        index,
        replaces: replaces?.image.itemId ?? null,
        image: { imageId: String(img.id), fileName: file.name, width: img.width, height: img.height, itemId: String(out.id), itemIndex: out.index },
        found: j.found,
        flags: j.flags.filter((f) => f.code !== 'pending'),
      });
      void refresh();
    } catch (e) {
      if (isUnreachable(e)) {
        // No answer: the file may or may not be stored. Retry asks the service first.
        setLost((m) => ({ ...m, [index]: { file, replaces, known } }));
        markLost(file.name);
        dispatch({ type: 'linkError', index, error: `${file.name} was not stored: the connection to the service was lost. Retry sends it again (once the service answers; nothing is stored twice).` });
        return;
      }
      dispatch({ type: 'linkError', index, error: messageOf(e) });
      if (await onStale(e, `${replaces ? 'replace' : 'add'} the image of link ${index + 1}`)) return;
      // The page shows what the service holds, whatever was refused.
      void refresh();
    }
  };

  /** Send a lost upload again, unless the service stored it before the connection dropped. */
  const retry = async (index: number) => {
    const l = lost[index];
    if (!l) return;
    const d = await refresh();
    if (!d) return; // still no answer: the message stays
    const link = state.chain.links[index];
    const landed = d.object.chain.find((c) => c.plates[0] === link.plates[0] && c.plates[1] === link.plates[1]
      && !l.known.includes(String(c.id)) && (c.filename.split('/').pop() ?? '').endsWith(l.file.name));
    setLost((m) => {
      const { [index]: _gone, ...rest } = m;
      return rest;
    });
    clearLost(l.file.name);
    if (landed) {
      dispatch({ type: 'linkError', index, error: null });
      dispatch({ type: 'notice', notice: { kind: 'info', text: `${l.file.name} had reached the service before the connection dropped: it is stored once, not sent again.` } });
      return;
    }
    await upload(index, l.file, l.replaces);
  };

  const remove = async (index: number, li: LinkImage) => {
    try {
      if (li.image.itemId) await api.deleteChainLink(state.sessionId!, { index: li.image.itemIndex ?? 0, id: li.image.itemId });
      if (li.image.itemId) dispatch({ type: 'clearLink', index, itemId: li.image.itemId });
      await refresh();
    } catch (e) {
      if (await onStale(e, `remove ${li.image.fileName} from link ${index + 1}`)) return;
      dispatch({ type: 'linkError', index, error: messageOf(e) });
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
          links={state.chain.links.map((l) => ({ plates: l.plates, status: linkStatus(l), label: countLabel(l.images.length), count: l.images.length }))}
        />
        <p className="hint">Green: both plates found and sharp. Orange: weak, or an image that will be left out. Red: no usable image (a plate is missing or the image belongs to another link). Dashed: no image yet. A second or third image of a link (taken from another position) strengthens the joint adjustment and the print-scale estimate.</p>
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
                <span className="badge none" data-testid={`link-${i}-count`}>{countLabel(l.images.length)}</span>
                <FileButton
                  label={l.uploading ? 'Uploading…' : l.images.length ? 'Add another image' : 'Upload image'}
                  accept={IMAGE_ACCEPT}
                  testid={l.images.length ? `link-${i}-add` : `link-${i}-file`}
                  primary={!l.images.length}
                  disabled={l.uploading}
                  onFiles={([f]) => upload(i, f)}
                />
              </>
            )
          }
        >
          <p className="hint">Photograph {l.plates[0]} and {l.plates[1]} together with the auxiliary camera, both plates whole and sharp.</p>
          {l.error && <Msg kind="error" testid={`link-${i}-error`}>{l.error}</Msg>}
          {lost[i] && !state.readOnly && (
            <button type="button" className="btn primary" data-testid={`link-${i}-retry`} disabled={l.uploading} onClick={() => void retry(i)}>
              Retry {lost[i].file.name}
            </button>
          )}
          {l.images.map((li, k) => (
            <LinkImageView
              key={li.image.itemId ?? li.image.imageId}
              link={l}
              linkIndex={i}
              k={k}
              li={li}
              readOnly={state.readOnly}
              onReplace={(f) => upload(i, f, li)}
              onRemove={() => remove(i, li)}
            />
          ))}
        </Card>
      ))}
    </div>
  );
}

/** One image of a link: preview with the plates found, its flags, Replace and Remove. The first
 * image's test ids are `link-<i>-…`, the others' `link-<i>-img-<k>-…`. */
function LinkImageView(props: { link: LinkDraft; linkIndex: number; k: number; li: LinkImage; readOnly: boolean; onReplace: (f: File) => void; onRemove: () => void }) {
  const { state } = useWizard();
  const { link: l, li, k } = props;
  const p = k === 0 ? `link-${props.linkIndex}` : `link-${props.linkIndex}-img-${k}`;
  const cams = state.setup.cameras;
  const order = state.setup.chainOrder;
  const others = l.images.filter((x) => x !== li && !unusable(x)).length;
  return (
    <div className="media-row link-image" data-testid={`${p}-image`} data-file={li.image.fileName}>
      <DetectionPreview
        imageId={li.image.imageId}
        width={li.image.width ?? Number(cams.find((c) => c.key === l.camera)?.width ?? 1600)}
        height={li.image.height ?? Number(cams.find((c) => c.key === l.camera)?.height ?? 1200)}
        found={li.found}
        order={order}
        testid={`${p}-preview`}
        alt={`Chain image of ${l.plates[0]} and ${l.plates[1]}: ${li.image.fileName}`}
      />
      <div>
        <p className="hint">
          {l.images.length > 1 ? `Image ${k + 1}: ` : ''}{li.image.fileName}{' '}
          {li.image.itemId && <span className="badge ok" data-testid={`${p}-stored`}>stored</span>}
        </p>
        {!props.readOnly && (
          <div className="row">
            <FileButton label="Replace image" accept={IMAGE_ACCEPT} testid={`${p}-file`} disabled={l.uploading} onFiles={([f]) => props.onReplace(f)} />
            <button type="button" className="btn small danger" data-testid={`${p}-remove`} disabled={l.uploading} onClick={props.onRemove}>Remove</button>
          </div>
        )}
        <PlateLegend found={li.found} expected={l.plates} order={order} testid={`${p}-legend`} />
        {!li.detected && <p className="muted">Detecting plates…</p>}
        {li.flags.map((f, n) => (
          <Msg key={n} kind={f.code === 'weak' ? 'warn' : 'error'} testid={`${p}-flag-${f.code}`}>{f.message}</Msg>
        ))}
        {unusable(li) && others > 0 && (
          <Msg kind="warn" testid={`${p}-left-out`}>The run leaves this image out (the link has {others === 1 ? 'another usable image' : `${others} other usable images`}); remove or replace it to use it.</Msg>
        )}
        {li.detected && !li.flags.length && <Msg kind="ok" testid={`${p}-ok`}>Both plates found.</Msg>}
      </div>
    </div>
  );
}
